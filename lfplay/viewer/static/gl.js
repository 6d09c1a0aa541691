// The WebGL2 light-field renderer: the kernels' algorithm (render.frag.glsl) in a fragment
// shader, a thread per pixel, into two float targets (colour + coverage, depth).
//
//   const r = new GLRenderer(gl, fragSource);       // throws where WebGL2 lacks what it needs
//   r.setScene(scene); r.setLookup(lookup); r.setFrame(colourBytes, depthBytes);
//   const out = r.draw(view, settings);             // {rgb, depth, cov} Float32Arrays, top row first
//
// A view is what one eye or one window needs: {origin: [x, y, z] relative to the rig origin
// (float64 in, float32 to the shader), rot: world_from_camera (9 numbers, row by row), k: [fx,
// fy, cx, cy], width, height}; a stereo or XR frame draws one view per eye.
// Settings: {mode: "plane" | "depth", focus (the focus plane's distance, or the focus
// sphere's radius), alpha, s, occlusion, search: {near, far, steps, bisect, cams, tol, cubic}}.

const LIST_W = 4096;

const VERTEX = `#version 300 es
in vec2 a_pos;
void main() { gl_Position = vec4(a_pos, 0.0, 1.0); }`;

export class GLRenderer {
  constructor(gl, fragSource, glslConstants) {
    this.gl = gl;
    if (!gl.getExtension("EXT_color_buffer_float")) throw new Error("EXT_color_buffer_float is missing");
    this.fragSource = fragSource;
    this.glslConstants = glslConstants;
    this.programs = new Map();
    this.textures = {};
    this.fbo = null;
    this.fboSize = [0, 0];
    const buf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 3, -1, -1, 3]), gl.STATIC_DRAW);
    this.quad = buf;
  }

  program(kind, depthMode, occlusion) {
    const key = `${kind}/${depthMode}/${occlusion}`;
    if (this.programs.has(key)) return this.programs.get(key);
    const gl = this.gl;
    const defines = `#version 300 es\n${this.glslConstants}#define ${kind === "plane" ? "KIND_PLANE" : "KIND_SPHERE"} 1\n`
      + `#define DEPTH_MODE ${depthMode ? 1 : 0}\n#define OCCLUSION ${occlusion ? 1 : 0}\n#define LIST_W ${LIST_W}\n`;
    const compile = (type, src) => {
      const sh = gl.createShader(type);
      gl.shaderSource(sh, src);
      gl.compileShader(sh);
      if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS)) throw new Error(`shader: ${gl.getShaderInfoLog(sh)}`);
      return sh;
    };
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, VERTEX));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, defines + this.fragSource));
    gl.bindAttribLocation(p, 0, "a_pos");
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(`program: ${gl.getProgramInfoLog(p)}`);
    const loc = {};
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) {
      const name = gl.getActiveUniform(p, i).name;
      loc[name] = gl.getUniformLocation(p, name);
    }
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

  /** One frame's tiles: colour (C, H, W, 3) uint8 or float32, depth (C, H, W) float32 or null. */
  setFrame(colour, depth) {
    const gl = this.gl;
    const [w, h] = this.scene.tile, n = this.scene.count;
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    this._texture("colour", gl.TEXTURE_2D_ARRAY);
    if (colour instanceof Float32Array) gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.RGB32F, w, h, n, 0, gl.RGB, gl.FLOAT, colour);
    else gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.RGB8, w, h, n, 0, gl.RGB, gl.UNSIGNED_BYTE, colour);
    this._texture("depth", gl.TEXTURE_2D_ARRAY);
    if (depth) gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.R32F, w, h, n, 0, gl.RED, gl.FLOAT, depth);
    else gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.R32F, 1, 1, 1, 0, gl.RED, gl.FLOAT, new Float32Array([1e30]));
  }

  _target(w, h) {
    const gl = this.gl;
    if (this.fbo && this.fboSize[0] === w && this.fboSize[1] === h) return;
    if (this.fbo) {
      gl.deleteFramebuffer(this.fbo);
      this.rbs.forEach((rb) => gl.deleteRenderbuffer(rb));
    }
    this.fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
    this.rbs = [0, 1].map((a) => {
      const rb = gl.createRenderbuffer();
      gl.bindRenderbuffer(gl.RENDERBUFFER, rb);
      gl.renderbufferStorage(gl.RENDERBUFFER, gl.RGBA32F, w, h);
      gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + a, gl.RENDERBUFFER, rb);
      return rb;
    });
    if (gl.checkFramebufferStatus(gl.FRAMEBUFFER) !== gl.FRAMEBUFFER_COMPLETE) throw new Error("float render target incomplete");
    this.fboSize = [w, h];
  }

  /** Render one view (see the module comment) and read it back: {rgb, depth, cov, width,
   *  height}, top row first. */
  draw(view, settings) {
    this.drawView(view, settings);
    return this.read(view.width, view.height);
  }

  /** Render one view into the float targets (no read-back: a later pass, or an XR eye's
   *  compositing, can take them from there). */
  drawView(view, settings) {
    const gl = this.gl;
    const depthMode = settings.mode === "depth";
    const {p, loc} = this.program(this.scene.kind, depthMode, depthMode && settings.occlusion);
    const w = view.width, h = view.height;
    this._target(w, h);
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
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
    bind(2, "colour", gl.TEXTURE_2D_ARRAY, "u_colour");
    bind(3, "depth", gl.TEXTURE_2D_ARRAY, "u_depth");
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
    set("u_pix0", "uniform2f", 0, 0);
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
  }

  /** The last drawView's outputs as Float32Arrays, top row first. */
  read(w, h) {
    const gl = this.gl;
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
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
