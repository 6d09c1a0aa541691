// The extension of uncovered pixels (coverage 0), the page's twin of kernels/fill.py and
// lfplay/reference/fill.py: every such pixel takes the colour of the nearest covered pixel to
// its left, right, above or below, the farthest (largest depth) among those no further than
// FILL_REACH times the nearest one's distance plus FILL_SLACK (ties: the nearer, then left,
// right, up, down); a second round fills rows and columns with no covered pixel from the
// first round's (a source's distance counts its own gap back to its covered pixel); then the
// filled pixels are smoothed along rows, then columns, over min(FILL_RADIUS,
// floor(FILL_SPREAD * gap)) pixels, with the filled neighbours whose gap is at most their own
// plus FILL_SLACK.
//
// extend(rgb, depth, cov, w, h, C): rgb Float32Array (w * h * 3, top row first), depth and cov
// Float32Array (w * h); rgb is filled in place. C: window.LFPLAY_CONSTANTS.

function round(rgb, depth, src, gap, w, h, C) {
  const n = w * h;
  const left = new Int32Array(n), right = new Int32Array(n), up = new Int32Array(n), down = new Int32Array(n);
  for (let i = 0; i < h; i++) {
    let last = -1;
    for (let j = 0; j < w; j++) { left[i * w + j] = last; if (src[i * w + j]) last = j; }
    last = -1;
    for (let j = w - 1; j >= 0; j--) { right[i * w + j] = last; if (src[i * w + j]) last = j; }
  }
  for (let j = 0; j < w; j++) {
    let last = -1;
    for (let i = 0; i < h; i++) { up[i * w + j] = last; if (src[i * w + j]) last = i; }
    last = -1;
    for (let i = h - 1; i >= 0; i--) { down[i * w + j] = last; if (src[i * w + j]) last = i; }
  }
  const out = rgb.slice();
  const srcOut = src.slice();
  const gapOut = gap.slice();
  const dist = new Float64Array(4), at = new Int32Array(4);
  for (let i = 0; i < h; i++) {
    for (let j = 0; j < w; j++) {
      const p = i * w + j;
      if (src[p]) continue;
      const cand = [left[p] >= 0 ? i * w + left[p] : -1, right[p] >= 0 ? i * w + right[p] : -1,
                    up[p] >= 0 ? up[p] * w + j : -1, down[p] >= 0 ? down[p] * w + j : -1];
      const off = [Math.abs(left[p] - j), Math.abs(right[p] - j), Math.abs(up[p] - i), Math.abs(down[p] - i)];
      let dmin = Infinity;
      for (let q = 0; q < 4; q++) {
        at[q] = cand[q];
        dist[q] = cand[q] >= 0 ? off[q] + gap[cand[q]] : Infinity;
        dmin = Math.min(dmin, dist[q]);
      }
      const lim = C.FILL_REACH * dmin + C.FILL_SLACK;
      let best = -1, bestZ = -1, bestD = Infinity;
      for (let q = 0; q < 4; q++) {
        if (at[q] < 0 || !(dist[q] <= lim)) continue;
        const z = depth[at[q]];
        if (best < 0 || z > bestZ || (z === bestZ && dist[q] < bestD)) { best = q; bestZ = z; bestD = dist[q]; }
      }
      if (best >= 0) {
        const s = at[best];
        out[3 * p] = rgb[3 * s]; out[3 * p + 1] = rgb[3 * s + 1]; out[3 * p + 2] = rgb[3 * s + 2];
        gapOut[p] = dist[best];
        srcOut[p] = 1;
      }
    }
  }
  return [out, srcOut, gapOut];
}

function smooth(rgb, filled, rad, gap, w, h, axis, C) {
  const out = rgb.slice();
  for (let i = 0; i < h; i++) {
    for (let j = 0; j < w; j++) {
      const p = i * w + j;
      const r = rad[p];
      if (!filled[p] || r <= 0) continue;
      const lim = Math.fround(gap[p] + C.FILL_SLACK);
      let a0 = 0, a1 = 0, a2 = 0, cnt = 0;
      for (let t = -r; t <= r; t++) {
        const ii = axis === 0 ? i + t : i, jj = axis === 1 ? j + t : j;
        if (ii < 0 || ii >= h || jj < 0 || jj >= w) continue;
        const q = ii * w + jj;
        if (!filled[q] || !(gap[q] <= lim)) continue;
        a0 = Math.fround(a0 + rgb[3 * q]); a1 = Math.fround(a1 + rgb[3 * q + 1]); a2 = Math.fround(a2 + rgb[3 * q + 2]);
        cnt += 1;
      }
      out[3 * p] = a0 / cnt; out[3 * p + 1] = a1 / cnt; out[3 * p + 2] = a2 / cnt;
    }
  }
  return out;
}

export function extend(rgb, depth, cov, w, h, C) {
  const n = w * h;
  let src = new Uint8Array(n);
  let any = false, all = true;
  for (let p = 0; p < n; p++) { src[p] = cov[p] > 0 ? 1 : 0; any = any || src[p] === 1; all = all && src[p] === 1; }
  if (!any || all) return rgb;
  let gap = new Float32Array(n);
  let cur = rgb;
  for (let r = 0; r < 2; r++) {
    [cur, src, gap] = round(cur, depth, src, gap, w, h, C);
    if (src.every((v) => v === 1)) break;
  }
  const filled = new Uint8Array(n), rad = new Int32Array(n);
  for (let p = 0; p < n; p++) {
    filled[p] = cov[p] > 0 ? 0 : 1;
    rad[p] = filled[p] ? Math.min(C.FILL_RADIUS, Math.floor(Math.fround(C.FILL_SPREAD * gap[p]))) : 0;
  }
  cur = smooth(cur, filled, rad, gap, w, h, 1, C);
  cur = smooth(cur, filled, rad, gap, w, h, 0, C);
  rgb.set(cur);
  return rgb;
}
