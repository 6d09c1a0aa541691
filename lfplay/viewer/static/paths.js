// Camera paths in the page: the keyframe JSON that `lfplay play --path` reads
// (lfplay/geometry/paths.py) and the same interpolation, so a path previewed here gives the
// poses `lfplay play` renders: positions on a centripetal Catmull-Rom spline through the
// keyframes (phantom end points by reflection; straight lines for two keyframes),
// orientations by slerp (shortest arc; lerp when nearly equal) between neighbouring keyframes,
// times clamped to the path's span.
//
//   const path = new CameraPath();
//   path.add({t: 0, position: [x, y, z], rotation: R});   // R: world_from_camera, 9 numbers row by row
//   path.poseAt(0.25);                                     // {position, rotation, orientation}
//   path.toJSON();                                         // {"keyframes": [{t, position, orientation}]}
//   CameraPath.fromJSON(obj, up);                          // keyframes with look_at or orientation

/** Unit quaternion (w, x, y, z) of a rotation matrix (row by row), Shepperd's method as
 *  lfplay.geometry.pose.matrix_to_quat. */
export function matToQuat(R) {
  const m = (r, c) => R[3 * r + c];
  const tr = m(0, 0) + m(1, 1) + m(2, 2);
  let q;
  if (tr > 0) {
    const s = Math.sqrt(tr + 1.0) * 2;
    q = [0.25 * s, (m(2, 1) - m(1, 2)) / s, (m(0, 2) - m(2, 0)) / s, (m(1, 0) - m(0, 1)) / s];
  } else if (m(0, 0) > m(1, 1) && m(0, 0) > m(2, 2)) {
    const s = Math.sqrt(1.0 + m(0, 0) - m(1, 1) - m(2, 2)) * 2;
    q = [(m(2, 1) - m(1, 2)) / s, 0.25 * s, (m(0, 1) + m(1, 0)) / s, (m(0, 2) + m(2, 0)) / s];
  } else if (m(1, 1) > m(2, 2)) {
    const s = Math.sqrt(1.0 + m(1, 1) - m(0, 0) - m(2, 2)) * 2;
    q = [(m(0, 2) - m(2, 0)) / s, (m(0, 1) + m(1, 0)) / s, 0.25 * s, (m(1, 2) + m(2, 1)) / s];
  } else {
    const s = Math.sqrt(1.0 + m(2, 2) - m(0, 0) - m(1, 1)) * 2;
    q = [(m(1, 0) - m(0, 1)) / s, (m(0, 2) + m(2, 0)) / s, (m(1, 2) + m(2, 1)) / s, 0.25 * s];
  }
  return qnorm(q);
}

function qnorm(q) {
  const n = Math.hypot(q[0], q[1], q[2], q[3]);
  return q.map((v) => v / n);
}

/** Rotation matrix (row by row) of a unit quaternion (w, x, y, z), as quat_to_matrix. */
export function quatToMat(q) {
  const [w, x, y, z] = q;
  return [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
          2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];
}

/** slerp_quat: shortest arc, lerp above a dot product of 0.9995, normalised. */
export function slerp(a, b, u) {
  let d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  if (d < 0) { b = b.map((v) => -v); d = -d; }
  let q;
  if (d > 0.9995) q = a.map((v, i) => v + u * (b[i] - v));
  else {
    const th = Math.acos(Math.min(1, d)), s = Math.sin(th);
    q = a.map((v, i) => (Math.sin((1 - u) * th) / s) * v + (Math.sin(u * th) / s) * b[i]);
  }
  return qnorm(q);
}

const dist3 = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
const lin = (a, wa, b, wb) => [a[0] * wa + b[0] * wb, a[1] * wa + b[1] * wb, a[2] * wa + b[2] * wb];

/** Centripetal (alpha 0.5) Catmull-Rom between p1 and p2 at u (Barry-Goldman), as _catmull_rom. */
export function catmullRom(p0, p1, p2, p3, u, alpha = 0.5) {
  const knot = (a, b) => Math.max(dist3(a, b) ** alpha, 1e-9);
  const t0 = 0, t1 = t0 + knot(p0, p1), t2 = t1 + knot(p1, p2), t3 = t2 + knot(p2, p3);
  if (dist3(p2, p1) < 1e-12) return p1.slice();
  const t = t1 + u * (t2 - t1);
  const a1 = lin(p0, (t1 - t) / (t1 - t0), p1, (t - t0) / (t1 - t0));
  const a2 = lin(p1, (t2 - t) / (t2 - t1), p2, (t - t1) / (t2 - t1));
  const a3 = lin(p2, (t3 - t) / (t3 - t2), p3, (t - t2) / (t3 - t2));
  const b1 = lin(a1, (t2 - t) / (t2 - t0), a2, (t - t0) / (t2 - t0));
  const b2 = lin(a2, (t3 - t) / (t3 - t1), a3, (t - t1) / (t3 - t1));
  return lin(b1, (t2 - t) / (t2 - t1), b2, (t - t1) / (t2 - t1));
}

export class CameraPath {
  constructor() { this.keys = []; }  // [{t, position, orientation}], t strictly increasing

  get start() { return this.keys.length ? this.keys[0].t : 0; }
  get end() { return this.keys.length ? this.keys[this.keys.length - 1].t : 0; }

  /** Add a keyframe {t, position, rotation | orientation}; t must be after the last one. */
  add(k) {
    const t = Number(k.t);
    if (!Number.isFinite(t)) throw new Error(`keyframe t: expected a finite number, got ${k.t}`);
    if (this.keys.length && !(t > this.end)) throw new Error(`keyframe t ${t}: not after the last keyframe (${this.end}); times must increase`);
    const q = k.orientation ? qnorm(k.orientation.map(Number)) : matToQuat(k.rotation);
    this.keys.push({t, position: k.position.map(Number), orientation: q});
  }

  /** The pose at time t: {position, orientation, rotation}. */
  poseAt(t) {
    const K = this.keys, n = K.length;
    if (!n) throw new Error("the path has no keyframes");
    const pose = (p, q) => ({position: p, orientation: q, rotation: quatToMat(q)});
    if (n === 1 || t <= K[0].t) return pose(K[0].position.slice(), K[0].orientation);
    if (t >= K[n - 1].t) return pose(K[n - 1].position.slice(), K[n - 1].orientation);
    let i = 0;
    while (i + 1 < n && K[i + 1].t <= t) i++;
    i = Math.min(Math.max(i, 0), n - 2);
    const u = (t - K[i].t) / (K[i + 1].t - K[i].t);
    const q = slerp(K[i].orientation, K[i + 1].orientation, u);
    const p1 = K[i].position, p2 = K[i + 1].position;
    let p;
    if (n > 2) {
      const p0 = i > 0 ? K[i - 1].position : lin(p1, 2, p2, -1);
      const p3 = i + 2 < n ? K[i + 2].position : lin(p2, 2, p1, -1);
      p = catmullRom(p0, p1, p2, p3, u);
    } else p = lin(p1, 1 - u, p2, u);
    return pose(p, q);
  }

  /** The keyframe JSON of `lfplay play --path`. */
  toJSON() {
    return {keyframes: this.keys.map((k) => ({t: k.t, position: k.position.slice(), orientation: k.orientation.slice()}))};
  }

  /** A path from keyframe JSON (look_at keyframes take `up`, default the given one). */
  static fromJSON(obj, up, lookAt) {
    if (!obj || !Array.isArray(obj.keyframes) || !obj.keyframes.length) throw new Error("path: expected a JSON object with a non-empty 'keyframes' list");
    const path = new CameraPath();
    obj.keyframes.forEach((k, i) => {
      if (!k || !Array.isArray(k.position) || k.position.length !== 3) throw new Error(`keyframes[${i}].position: expected 3 numbers`);
      if (("look_at" in k) === ("orientation" in k)) throw new Error(`keyframes[${i}]: expected exactly one of 'look_at' or 'orientation'`);
      const rotation = k.look_at ? lookAt(k.position.map(Number), k.look_at.map(Number), (k.up || up).map(Number)) : undefined;
      path.add({t: k.t, position: k.position, orientation: k.orientation, rotation});
    });
    return path;
  }
}
