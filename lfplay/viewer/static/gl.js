// The WebGL2 light-field renderer: the kernels' algorithm (render.frag.glsl) in a fragment
// shader, a thread per pixel, into two float targets (colour + coverage, depth), and the
// display pass that puts a drawn view on screen without reading it back.
//
//   const r = new GLRenderer(gl, fragSource);       // throws where WebGL2 lacks what it needs
//   r.setScene(scene); r.setLookup(lookup); r.setFrame(colourBytes, depthBytes);
//   r.drawView(view, settings);                     // into the float targets (the GPU only)
//   r.setFrame(c0, d0, 1); r.drawLoopFade(view, settings, w0);  // the loop's fade (below)
//   r.present(framebuffer, [x, y, w, h], opts);     // onto the canvas or an XR eye's viewport
//   const out = r.read(w, h);                       // {rgb, depth, cov} Float32Arrays, top row first
//
// A view is what one eye or one window needs: {origin: [x, y, z] relative to the rig origin
// (float64 in, float32 to the shader), rot: world_from_camera (9 numbers, row by row), k: [fx,
// fy, cx, cy], width, height, pix0 (optional [column, row]: the frame pixel of the target's
// first pixel, so a 1 x 1 view at pix0 is one pixel of the full view)}; a stereo or XR frame
// draws one view per eye. Settings: {mode: "plane" | "depth", focus (the focus plane's
// distance, or the focus sphere's radius), alpha, s, occlusion, search: {near, far, steps,
// bisect, cams, tol, cubic}}.
//
// present() is for display only: it extends uncovered pixels on the GPU with the first round
// of the fill's rule (the farthest of the nearest covered pixels left, right, above and below
// within FILL_REACH x the nearest distance + FILL_SLACK, up to PRESENT_REACH pixels away; no
// second round, no smoothing) and encodes linear assets to sRGB. Exact frames (the fill of
// kernels/fill.py) are read() back and extended by fill.js.
//
// Two frames can be held at once (setFrame's slot 0 and 1): the loop's fade into frame 0
// (Player.render: (1 - w0) x the frame's view + w0 x frame 0's view) draws both and mixes
// them on the GPU for display (drawLoopFade; a pixel is covered where both views cover it, the
// depth and coverage are those of the frame with the larger weight); exact frames read both
// views back and mix them after the fill, as Player.render does.

const LIST_W = 4096;

const PRESENT_REACH = 128;

const VERTEX = `#version 300 es
in vec2 a_pos;
void main() { gl_Position = vec4(a_pos, 0.0, 1.0); }`;

const PRESENT = `#version 300 es
precision highp float;
precision highp int;
uniform highp sampler2D u_rgbc;
uniform highp sampler2D u_dep;
uniform ivec2 u_size;     // the drawn view's size
uniform ivec2 u_vp0;      // the viewport's lower-left pixel in the framebuffer
uniform int u_fill;
uniform int u_srgb;
uniform float u_reach;
uniform float u_slack;
out vec4 o_col;
vec3 enc(vec3 c) {
  return mix(12.92 * c, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}
void main() {
  ivec2 q = ivec2(gl_FragCoord.xy) - u_vp0;
  ivec2 p = ivec2(q.x, u_size.y - 1 - q.y);   // the view's row 0 is its top row
  vec4 c = texelFetch(u_rgbc, p, 0);
  vec3 rgb = c.rgb;
  if (c.a <= 0.0 && u_fill == 1) {
    ivec2 dirs[4] = ivec2[4](ivec2(-1, 0), ivec2(1, 0), ivec2(0, -1), ivec2(0, 1));
    float dist[4];
    vec3 col[4];
    float z[4];
    float dmin = 1.0e30;
    for (int d = 0; d < 4; d++) {
      dist[d] = 1.0e30;
      for (int s = 1; s <= ${PRESENT_REACH}; s++) {
        ivec2 r = p + dirs[d] * s;
        if (r.x < 0 || r.y < 0 || r.x >= u_size.x || r.y >= u_size.y) break;
        vec4 v = texelFetch(u_rgbc, r, 0);
        if (v.a > 0.0) { dist[d] = float(s); col[d] = v.rgb; z[d] = texelFetch(u_dep, r, 0).r; break; }
      }
      dmin = min(dmin, dist[d]);
    }
    float lim = u_reach * dmin + u_slack;
    float bz = -1.0, bd = 1.0e30;
    for (int d = 0; d < 4; d++) {
      if (dist[d] >= 1.0e30 || !(dist[d] <= lim)) continue;
      if (z[d] > bz || (z[d] == bz && dist[d] < bd)) { bz = z[d]; bd = dist[d]; rgb = col[d]; }
    }
  }
  rgb = clamp(rgb, 0.0, 1.0);
  o_col = vec4(u_srgb == 1 ? enc(rgb) : rgb, 1.0);
}`;

const MIX = `#version 300 es
precision highp float;
uniform highp sampler2D u_a_rgbc;
uniform highp sampler2D u_a_dep;
uniform highp sampler2D u_b_rgbc;
uniform highp sampler2D u_b_dep;
uniform float u_w;        // the weight of b
layout(location = 0) out vec4 o_rgbc;
layout(location = 1) out vec4 o_dep;
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec4 a = texelFetch(u_a_rgbc, p, 0), b = texelFetch(u_b_rgbc, p, 0);
  bool toB = u_w >= 0.5;
  float cov = (a.a > 0.0 && b.a > 0.0) ? (toB ? b.a : a.a) : 0.0;
  o_rgbc = vec4((1.0 - u_w) * a.rgb + u_w * b.rgb, cov);
  o_dep = toB ? texelFetch(u_b_dep, p, 0) : texelFetch(u_a_dep, p, 0);
}`;

const POINTS_V = `#version 300 es
precision highp float;
in vec3 a_cam;            // a camera's centre, relative to the rig origin
uniform vec3 u_origin;
uniform mat3 u_view_rot;  // world_from_camera
uniform vec4 u_view_k;
uniform ivec2 u_size;
void main() {
  vec3 q = transpose(u_view_rot) * (a_cam - u_origin);
  float z = -q.z;
  if (z <= 1.0e-6) { gl_Position = vec4(2.0, 2.0, 2.0, 1.0); gl_PointSize = 0.0; return; }
  float u = u_view_k.x * q.x / z + u_view_k.z;
  float v = -u_view_k.y * q.y / z + u_view_k.w;   // row from the top
  gl_Position = vec4(2.0 * u / float(u_size.x) - 1.0, 1.0 - 2.0 * v / float(u_size.y), 0.0, 1.0);
  gl_PointSize = 5.0;
}`;

const POINTS_F = `#version 300 es
precision mediump float;
out vec4 o_col;
void main() { o_col = vec4(1.0, 0.75, 0.1, 1.0); }`;

const REDUCE = `#version 300 es
precision highp float;
precision highp int;
uniform highp sampler2D u_rgbc;
uniform ivec2 u_size;
uniform int u_cells;
out vec4 o_col;
void main() {
  ivec2 c = ivec2(gl_FragCoord.xy);
  ivec2 a = c * u_size / u_cells, b = (c + 1) * u_size / u_cells;
  float none = 0.0, all = 0.0;
  for (int y = a.y; y < b.y; y++) for (int x = a.x; x < b.x; x++) {
    none += texelFetch(u_rgbc, ivec2(x, y), 0).a <= 0.0 ? 1.0 : 0.0;
    all += 1.0;
  }
  o_col = vec4(none, all, 0.0, 1.0);
}`;

export class GLRenderer {
  constructor(gl, fragSource, glslConstants) {
    this.gl = gl;
    if (!gl.getExtension("EXT_color_buffer_float")) throw new Error("EXT_color_buffer_float is missing");
    this.fragSource = fragSource;
    this.glslConstants = glslConstants;
    this.programs = new Map();
    this.textures = {};
    this.targets = new Map();   // "WxH" -> {fbo, tex: [rgbc, depth]}
    this.current = null;        // the target of the last drawView
    this.draws = 0;             // drawView calls
    this.presents = 0;          // present calls
    const buf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 3, -1, -1, 3]), gl.STATIC_DRAW);
    this.quad = buf;
  }

  _link(vsrc, fsrc, attribs) {
    const gl = this.gl;
    const compile = (type, src) => {
      const sh = gl.createShader(type);
      gl.shaderSource(sh, src);
      gl.compileShader(sh);
      if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS)) throw new Error(`shader: ${gl.getShaderInfoLog(sh)}`);
      return sh;
    };
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, vsrc));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, fsrc));
    attribs.forEach((a, i) => gl.bindAttribLocation(p, i, a));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(`program: ${gl.getProgramInfoLog(p)}`);
    const loc = {};
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) {
      const name = gl.getActiveUniform(p, i).name;
      loc[name] = gl.getUniformLocation(p, name);
    }
    return {p, loc};
  }

  _aux(name, vsrc, fsrc, attribs) {
    if (!this.programs.has(name)) this.programs.set(name, this._link(vsrc, fsrc, attribs));
    return this.programs.get(name);
  }

  program(kind, depthMode, occlusion) {
    const key = `${kind}/${depthMode}/${occlusion}`;
    if (this.programs.has(key)) return this.programs.get(key);
    const gl = this.gl;
    const defines = `#version 300 es\n${this.glslConstants}#define ${kind === "plane" ? "KIND_PLANE" : "KIND_SPHERE"} 1\n`
      + `#define DEPTH_MODE ${depthMode ? 1 : 0}\n#define OCCLUSION ${occlusion ? 1 : 0}\n#define LIST_W ${LIST_W}\n`;
    const {p, loc} = this._link(VERTEX, defines + this.fragSource, ["a_pos"]);
    const entry = {p, loc};
    this.programs.set(key, entry);
    return entry;
  }

  _texture(name, target) {
    const gl = this.gl;
    if (this.textures[name]) gl.deleteTexture(this.textures[name]);
    const t = gl.createTexture();
    gl.bindTexture(target, t);
    gl.texParameteri(target, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(target, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(target, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(target, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    this.textures[name] = t;
    return t;
  }

  /** The cameras: scene.cameras {pos, rot (camera_from_world, row by row), k, x}, float32 values. */
  setScene(scene) {
    const gl = this.gl;
    const cams = scene.cameras, n = scene.count;
    const data = new Float32Array(n * 6 * 4);
    for (let c = 0; c < n; c++) {
      const o = c * 24;
      data.set([cams.pos[3 * c], cams.pos[3 * c + 1], cams.pos[3 * c + 2], 0], o);
      for (let r = 0; r < 3; r++) data.set([cams.rot[9 * c + 3 * r], cams.rot[9 * c + 3 * r + 1], cams.rot[9 * c + 3 * r + 2], 0], o + 4 + 4 * r);
      data.set(cams.k.slice(4 * c, 4 * c + 4), o + 16);
      data.set([cams.x[3 * c], cams.x[3 * c + 1], cams.x[3 * c + 2], 0], o + 20);
    }
    this._texture("cams", gl.TEXTURE_2D);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, 6, n, 0, gl.RGBA, gl.FLOAT, data);
    this.scene = scene;
  }

  /** The lookup lists and the rig's uniforms for one aperture (/api/lookup). */
  setLookup(lookup) {
    const gl = this.gl;
    const all = lookup.cell_start.concat(lookup.cell_items);
    const rows = Math.max(1, Math.ceil(all.length / LIST_W));
    const data = new Int32Array(rows * LIST_W);
    data.set(all);
    this._texture("lists", gl.TEXTURE_2D);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.R32I, LIST_W, rows, 0, gl.RED_INTEGER, gl.INT, data);
    this.lookup = lookup;
  }

  /** One frame's tiles: colour (C, H, W, 3) uint8 or float32, depth (C, H, W) float32 or null,
   *  into frame slot 0 (what drawView draws by default) or 1 (the loop fade's frame 0). */
  setFrame(colour, depth, slot = 0) {
    const gl = this.gl;
    const [w, h] = this.scene.tile, n = this.scene.count;
    const sfx = slot ? String(slot) : "";
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    this._texture("colour" + sfx, gl.TEXTURE_2D_ARRAY);
    if (colour instanceof Float32Array) gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.RGB32F, w, h, n, 0, gl.RGB, gl.FLOAT, colour);
    else gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.RGB8, w, h, n, 0, gl.RGB, gl.UNSIGNED_BYTE, colour);
    this._texture("depth" + sfx, gl.TEXTURE_2D_ARRAY);
    if (depth) gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.R32F, w, h, n, 0, gl.RED, gl.FLOAT, depth);
    else gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.R32F, 1, 1, 1, 0, gl.RED, gl.FLOAT, new Float32Array([1e30]));
  }

  _target(w, h, tag = "") {
    const gl = this.gl;
    const key = `${w}x${h}${tag}`;
    let t = this.targets.get(key);
    if (t) {  // the most recently used last: the oldest goes first
      this.targets.delete(key);
      this.targets.set(key, t);
    } else {
      if (this.targets.size >= 9) {  // the oldest size goes (a window resized, an old export size)
        const [k0, t0] = this.targets.entries().next().value;
        gl.deleteFramebuffer(t0.fbo);
        t0.tex.forEach((x) => gl.deleteTexture(x));
        this.targets.delete(k0);
      }
      const fbo = gl.createFramebuffer();
      gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
      const tex = [0, 1].map((a) => {
        const x = gl.createTexture();
        gl.bindTexture(gl.TEXTURE_2D, x);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
        gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RGBA32F, w, h);
        gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + a, gl.TEXTURE_2D, x, 0);
        return x;
      });
      if (gl.checkFramebufferStatus(gl.FRAMEBUFFER) !== gl.FRAMEBUFFER_COMPLETE) throw new Error("float render target incomplete");
      t = {fbo, tex, w, h};
      this.targets.set(key, t);
    }
    this.current = t;
    return t;
  }

  /** Render one view (see the module comment) and read it back: {rgb, depth, cov, width,
   *  height}, top row first. */
  draw(view, settings) {
    this.drawView(view, settings);
    return this.read(view.width, view.height);
  }

  /** Render one view into the float targets (no read-back: a later pass, or an XR eye's
   *  compositing, can take them from there). */
  drawView(view, settings, slot = 0, tag = "") {
    const gl = this.gl;
    const depthMode = settings.mode === "depth";
    const {p, loc} = this.program(this.scene.kind, depthMode, depthMode && settings.occlusion);
    const w = view.width, h = view.height;
    const tgt = this._target(w, h, tag);
    const sfx = slot ? String(slot) : "";
    gl.bindFramebuffer(gl.FRAMEBUFFER, tgt.fbo);
    gl.drawBuffers([gl.COLOR_ATTACHMENT0, gl.COLOR_ATTACHMENT1]);
    gl.viewport(0, 0, w, h);
    gl.useProgram(p);
    const bind = (unit, name, target, uniform) => {
      gl.activeTexture(gl.TEXTURE0 + unit);
      gl.bindTexture(target, this.textures[name]);
      if (loc[uniform]) gl.uniform1i(loc[uniform], unit);
    };
    bind(0, "cams", gl.TEXTURE_2D, "u_cams");
    bind(1, "lists", gl.TEXTURE_2D, "u_lists");
    bind(2, "colour" + sfx, gl.TEXTURE_2D_ARRAY, "u_colour");
    bind(3, "depth" + sfx, gl.TEXTURE_2D_ARRAY, "u_depth");
    const L = this.lookup, S = this.scene;
    const set = (name, fn, ...v) => { if (loc[name]) gl[fn](loc[name], ...v); };
    set("u_ncams", "uniform1i", S.count);
    set("u_items", "uniform1i", L.cell_start.length);
    set("u_near", "uniform1f", L.near);
    set("u_tile", "uniform2i", S.tile[0], S.tile[1]);
    set("u_origin", "uniform3f", Math.fround(view.origin[0]), Math.fround(view.origin[1]), Math.fround(view.origin[2]));
    const R = view.rot;  // row by row; GLSL mat3 is column-major
    set("u_view_rot", "uniformMatrix3fv", false, new Float32Array([R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]]));
    set("u_view_k", "uniform4f", view.k[0], view.k[1], view.k[2], view.k[3]);
    set("u_pix0", "uniform2f", view.pix0 ? view.pix0[0] : 0, view.pix0 ? view.pix0[1] : 0);
    set("u_focus", "uniform1f", settings.focus);
    set("u_alpha", "uniform1f", settings.alpha);
    set("u_s", "uniform1f", settings.s);
    const sp = settings.search || {near: 1, far: 2, steps: 0, bisect: 0, cams: 4, tol: 0, cubic: 0};
    set("u_snear", "uniform1f", sp.near);
    set("u_sfar", "uniform1f", sp.far);
    set("u_steps", "uniform1i", sp.steps);
    set("u_bisect", "uniform1i", sp.bisect);
    set("u_scams", "uniform1i", sp.cams);
    set("u_tol", "uniform1f", sp.tol);
    set("u_cubic", "uniform1f", sp.cubic);
    if (S.kind === "plane") {
      set("u_n", "uniform3fv", L.n);
      set("u_uaxis", "uniform3fv", L.u_axis);
      set("u_vaxis", "uniform3fv", L.v_axis);
      set("u_grid_origin", "uniform2fv", L.grid_origin);
      set("u_cell", "uniform1f", L.cell);
      set("u_gnx", "uniform1i", L.gnx);
      set("u_gny", "uniform1i", L.gny);
      set("u_view_ok", "uniform1i", L.view_ok);
      set("u_view_x", "uniform3fv", L.view_x);
      set("u_view_y", "uniform3fv", L.view_y);
      set("u_view_ab", "uniform4fv", L.view_ab);
      set("u_view_slope", "uniform4fv", L.view_slope);
    } else {
      set("u_radius", "uniform1f", L.radius);
      set("u_facing", "uniform1f", L.facing);
      set("u_grid", "uniform1i", L.grid);
      set("u_reach", "uniform1f", L.reach);
      set("u_reach_a", "uniform1f", L.reach_a);
      set("u_aperture_cells", "uniform1i", L.aperture_cells);
      set("u_k_cells", "uniform1i", L.k_cells);
      set("u_x_cells", "uniform1i", L.x_cells);
    }
    gl.bindBuffer(gl.ARRAY_BUFFER, this.quad);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    this.draws += 1;
  }

  /** The loop's fade for display: the view of slot 0's frame and of slot 1's (frame 0) mixed
   *  with weight w0 of frame 0 (the module comment), left as the target present() shows. */
  drawLoopFade(view, settings, w0) {
    const gl = this.gl;
    const a = (this.drawView(view, settings, 0, "/a"), this.current);
    const b = (this.drawView(view, settings, 1, "/b"), this.current);
    const out = this._target(view.width, view.height, "/mix");
    const {p, loc} = this._aux("mix", VERTEX, MIX, ["a_pos"]);
    gl.bindFramebuffer(gl.FRAMEBUFFER, out.fbo);
    gl.drawBuffers([gl.COLOR_ATTACHMENT0, gl.COLOR_ATTACHMENT1]);
    gl.viewport(0, 0, view.width, view.height);
    gl.useProgram(p);
    [[a.tex[0], "u_a_rgbc"], [a.tex[1], "u_a_dep"], [b.tex[0], "u_b_rgbc"], [b.tex[1], "u_b_dep"]].forEach(([t, u], i) => {
      gl.activeTexture(gl.TEXTURE0 + i);
      gl.bindTexture(gl.TEXTURE_2D, t);
      gl.uniform1i(loc[u], i);
    });
    gl.uniform1f(loc.u_w, w0);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.quad);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    this.current = out;
  }

  /** Put the last drawView's target on screen: into ``framebuffer`` (null: the canvas; an XR
   *  layer's framebuffer for an eye) at ``viewport`` [x, y, w, h] (the view's size), with the
   *  GPU fill of uncovered pixels (opts.fill, default on) and sRGB encoding (opts.srgb: a
   *  linear asset); opts.cameras: {pos (the scene's camera centres), view} draws each camera's
   *  centre as a point over it. No read-back. */
  present(framebuffer, viewport, opts = {}) {
    const gl = this.gl;
    const t = this.current;
    const C = window.LFPLAY_CONSTANTS;
    const {p, loc} = this._aux("present", VERTEX, PRESENT, ["a_pos"]);
    gl.bindFramebuffer(gl.FRAMEBUFFER, framebuffer);
    if (framebuffer === null) gl.drawBuffers([gl.BACK]);
    gl.viewport(viewport[0], viewport[1], viewport[2], viewport[3]);
    gl.useProgram(p);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, t.tex[0]);
    gl.uniform1i(loc.u_rgbc, 0);
    gl.activeTexture(gl.TEXTURE1);
    gl.bindTexture(gl.TEXTURE_2D, t.tex[1]);
    gl.uniform1i(loc.u_dep, 1);
    gl.uniform2i(loc.u_size, t.w, t.h);
    gl.uniform2i(loc.u_vp0, viewport[0], viewport[1]);
    gl.uniform1i(loc.u_fill, opts.fill === false ? 0 : 1);
    gl.uniform1i(loc.u_srgb, opts.srgb ? 1 : 0);
    gl.uniform1f(loc.u_reach, C ? C.FILL_REACH : 2.0);
    gl.uniform1f(loc.u_slack, C ? C.FILL_SLACK : 2.0);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.quad);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    if (opts.cameras) this._points(opts.cameras.pos, opts.cameras.view);
    this.presents += 1;
  }

  _points(pos, view) {
    const gl = this.gl;
    const {p, loc} = this._aux("points", POINTS_V, POINTS_F, ["a_cam"]);
    if (!this.camBuf) {
      this.camBuf = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, this.camBuf);
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(pos), gl.STATIC_DRAW);
    }
    gl.useProgram(p);
    const R = view.rot;
    gl.uniform3f(loc.u_origin, view.origin[0], view.origin[1], view.origin[2]);
    gl.uniformMatrix3fv(loc.u_view_rot, false, new Float32Array([R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]]));
    gl.uniform4f(loc.u_view_k, view.k[0], view.k[1], view.k[2], view.k[3]);
    gl.uniform2i(loc.u_size, view.width, view.height);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.camBuf);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 3, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.POINTS, 0, pos.length / 3);
  }

  /** The share of the last drawn view's pixels with coverage 0 (nothing captured there), from a
   *  cells x cells reduction on the GPU: a read-back of cells^2 pixels, not of the view. */
  uncovered(cells = 8) {
    const gl = this.gl;
    const t = this.current;
    const {p, loc} = this._aux("reduce", VERTEX, REDUCE, ["a_pos"]);
    const small = this._target(cells, cells);
    this.current = t;
    gl.bindFramebuffer(gl.FRAMEBUFFER, small.fbo);
    gl.drawBuffers([gl.COLOR_ATTACHMENT0, gl.NONE]);
    gl.viewport(0, 0, cells, cells);
    gl.useProgram(p);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, t.tex[0]);
    gl.uniform1i(loc.u_rgbc, 0);
    gl.uniform2i(loc.u_size, t.w, t.h);
    gl.uniform1i(loc.u_cells, cells);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.quad);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    const a = new Float32Array(cells * cells * 4);
    gl.readBuffer(gl.COLOR_ATTACHMENT0);
    gl.readPixels(0, 0, cells, cells, gl.RGBA, gl.FLOAT, a);
    let none = 0, all = 0;
    for (let q = 0; q < cells * cells; q++) { none += a[4 * q]; all += a[4 * q + 1]; }
    return all > 0 ? none / all : 0;
  }

  /** The last drawView's outputs as Float32Arrays, top row first. */
  read(w, h) {
    const gl = this.gl;
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.current.fbo);
    const a = new Float32Array(w * h * 4), b = new Float32Array(w * h * 4);
    gl.readBuffer(gl.COLOR_ATTACHMENT0);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.FLOAT, a);
    gl.readBuffer(gl.COLOR_ATTACHMENT1);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.FLOAT, b);
    const rgb = new Float32Array(w * h * 3), depth = new Float32Array(w * h), cov = new Float32Array(w * h);
    for (let q = 0; q < w * h; q++) {
      rgb[3 * q] = a[4 * q]; rgb[3 * q + 1] = a[4 * q + 1]; rgb[3 * q + 2] = a[4 * q + 2];
      cov[q] = a[4 * q + 3];
      depth[q] = b[4 * q];
    }
    return {rgb, depth, cov, width: w, height: h};
  }
}
