// The colour atlas video decoded in the page: WebCodecs' VideoDecoder fed the packets the
// server stores (/api/gop/K: the GOP of keyframe K in decode order, each packet tagged with its
// frame index), its frames converted to the (C, H, W, 3) uint8 tiles GLRenderer.setFrame takes.
//
//   const why = await PageVideo.unsupported(scene.video);   // null: this browser decodes it
//   const v = new PageVideo(scene, fetchGop);                // fetchGop(K) -> ArrayBuffer
//   const tiles = await v.tiles(i);                          // frame i's colour tiles
//
// Frame i decodes from the keyframe at or before it (scene.video.keys, display indices): its
// whole GOP is decoded and flushed at once, every frame of it kept (the last `keep` frames), so
// playing forward decodes each GOP once. A packet's timestamp is its frame index, so each
// decoded frame is identified by the index the Player gives it, whatever the codec's reordering.
//
// Y'CbCr to RGB is the Player's: the decoded planes (copyTo: I420, I422, I444 or NV12) through
// the BT.709 matrix at full range (the manifest's color_matrix / color_range; limited range
// and BT.601 too), chroma taken from the sample covering the pixel, rounded to 8 bits: no
// browser colour management touches the values.

const US_PER_FRAME = 1000;  // chunk timestamps: frame index x this (an identifier, not a time)

const MATRICES = {bt709: [0.2126, 0.0722], bt601: [0.299, 0.114], smpte170m: [0.299, 0.114], bt470bg: [0.299, 0.114]};

function b64bytes(s) {
  const bin = atob(s);
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}

function config(info) {
  return {codec: info.codec, description: b64bytes(info.description), codedWidth: info.width, codedHeight: info.height,
          optimizeForLatency: true};
}

export class PageVideo {
  /** null where this browser can decode the stream `info` (scene.video), else why not. */
  static async unsupported(info) {
    if (!info) return "the colour is not one H.264 stream (PNG, EXR, FFV1, H.265, AV1 or camera groups)";
    if (typeof VideoDecoder !== "function") return "this browser has no WebCodecs VideoDecoder";
    if (!MATRICES[info.color_matrix]) return `Y'CbCr matrix ${info.color_matrix} is not handled here`;
    try {
      const r = await VideoDecoder.isConfigSupported(config(info));
      return r.supported ? null : `this browser cannot decode ${info.codec}`;
    } catch (e) {
      return `this browser cannot decode ${info.codec} (${e.message})`;
    }
  }

  constructor(scene, fetchGop, keep = 16) {
    this.info = scene.video;
    this.tile = scene.tile;
    this.count = scene.count;
    this.fetchGop = fetchGop;
    this.keep = Math.max(keep, 1);
    this.frames = new Map();     // frame index -> Uint8Array tiles (insertion order: oldest first)
    this.pending = new Map();    // keyframe -> promise of its GOP decoded
    this.decodedGops = 0;        // GOPs decoded (stats)
    this.queue = Promise.resolve();
  }

  keyOf(i) {
    let k = this.info.keys[0];
    for (const q of this.info.keys) if (q <= i) k = q;
    return k;
  }

  /** Frame i's colour tiles, (C, H, W, 3) uint8 row-major: a promise. */
  async tiles(i) {
    if (!(i >= 0 && i < this.info.frames)) throw new Error(`frame ${i}: the video has ${this.info.frames} readable frames`);
    if (this.frames.has(i)) return this.frames.get(i);
    const k = this.keyOf(i);
    if (!this.pending.has(k)) {
      // one GOP at a time through the one decoder
      const p = this.queue.then(() => this._decodeGop(k));
      this.queue = p.catch(() => {});
      this.pending.set(k, p);
      p.then(() => this.pending.delete(k), () => this.pending.delete(k));
    }
    await this.pending.get(k);
    if (!this.frames.has(i)) throw new Error(`frame ${i} did not come out of the decoder`);
    return this.frames.get(i);
  }

  async _decodeGop(k) {
    const buf = await this.fetchGop(k);
    const dv = new DataView(buf);
    const n = dv.getUint32(0, true);
    const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
    const out = [];
    let failed = null;
    const dec = new VideoDecoder({output: (f) => out.push(f), error: (e) => { failed = e; }});
    try {
      dec.configure(config(this.info));
      let off = 4 + n;
      for (const [frame, key, size] of head) {
        dec.decode(new EncodedVideoChunk({type: key ? "key" : "delta", timestamp: frame * US_PER_FRAME,
                                          data: new Uint8Array(buf, off, size)}));
        off += size;
      }
      await dec.flush();
      if (failed) throw failed;
      for (const f of out) {
        const i = Math.round(f.timestamp / US_PER_FRAME);
        const t = await this._convert(f);
        this.frames.delete(i);
        this.frames.set(i, t);
        while (this.frames.size > this.keep) this.frames.delete(this.frames.keys().next().value);
      }
      this.decodedGops += 1;
    } catch (e) {
      throw new Error(`decoding the GOP of frame ${k}: ${(failed || e).message || e}`);
    } finally {
      for (const f of out) f.close();
      if (dec.state !== "closed") dec.close();
    }
  }

  /** A decoded VideoFrame -> the frame's tiles (the module comment's conversion). */
  async _convert(f) {
    const fmt = f.format;
    const sub = {I420: [1, 1], I422: [1, 0], I444: [0, 0], NV12: [1, 1]}[fmt];
    if (!sub) throw new Error(`decoded pixel format ${fmt} is not handled here`);
    const W = f.visibleRect ? f.visibleRect.width : f.displayWidth, H = f.visibleRect ? f.visibleRect.height : f.displayHeight;
    const data = new Uint8Array(f.allocationSize());
    const layout = await f.copyTo(data);
    const [sx, sy] = sub;
    const Y = layout[0], U = layout[1], V = fmt === "NV12" ? layout[1] : layout[2];
    const step = fmt === "NV12" ? 2 : 1, vOff = fmt === "NV12" ? 1 : 0;
    const [kr, kb] = MATRICES[this.info.color_matrix];
    const kg = 1 - kr - kb;
    const full = this.info.color_range !== "limited" && this.info.color_range !== "tv";
    const ys = full ? 1 : 255 / 219, yo = full ? 0 : 16, cs = full ? 1 : 255 / 224;
    const cr2r = 2 * (1 - kr), cb2b = 2 * (1 - kb);
    const cb2g = -2 * (1 - kb) * kb / kg, cr2g = -2 * (1 - kr) * kr / kg;
    const [tw, th] = this.tile, cols = this.info.columns, n = this.count;
    const rows = Math.ceil(n / cols);
    if (cols * tw > W || rows * th > H) throw new Error(`decoded ${W}x${H} px, smaller than the atlas`);
    const tiles = new Uint8Array(n * th * tw * 3);
    const clamp = (x) => (x <= 0 ? 0 : x >= 255 ? 255 : Math.round(x));
    for (let y = 0; y < rows * th; y++) {
      const yr = Y.offset + y * Y.stride, cy = y >> sy;
      const ur = U.offset + cy * U.stride, vr = V.offset + cy * V.stride;
      const tr = Math.floor(y / th), ty = y - tr * th;
      for (let x = 0; x < cols * tw; x++) {
        const tc = Math.floor(x / tw), c = tr * cols + tc;
        if (c >= n) continue;
        const cx = (x >> sx) * step;
        const l = (data[yr + x] - yo) * ys, cb = (data[ur + cx] - 128) * cs, cr = (data[vr + cx + vOff] - 128) * cs;
        const o = ((c * th + ty) * tw + (x - tc * tw)) * 3;
        tiles[o] = clamp(l + cr2r * cr);
        tiles[o + 1] = clamp(l + cb2g * cb + cr2g * cr);
        tiles[o + 2] = clamp(l + cb2b * cb);
      }
    }
    return tiles;
  }
}
