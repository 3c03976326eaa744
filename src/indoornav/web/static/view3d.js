"use strict";
// The optional 3D view: the area's mesh (no ceilings) with the planned path and the camera of
// the current keyframe, in plain WebGL2 (no library). Drag to orbit, wheel to zoom. It listens
// to the page's "indoornav:meta", "indoornav:path" and "indoornav:pose" events.

(function () {
  const view = { gl: null, meta: null, mesh: null, path: null, pose: null, az: -Math.PI / 2 + 0.3, el: 0.95, dist: 30,
    ready: false, error: null };
  window.indoornav3d = view;
  const canvas = document.getElementById("view3d");
  const button = document.getElementById("show3d");
  const note = document.getElementById("view3d-note");
  if (!canvas || !button) return;

  // -- small matrix helpers (column-major, as WebGL wants) --------------------------------
  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0];
  }
  function lookAt(e, c, up) {
    const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    const z = norm(sub(e, c)), x = norm(cross(up, z)), y = cross(z, x);
    return [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, e), -dot(y, e), -dot(z, e), 1];
  }
  function mul(a, b) {
    const o = new Array(16).fill(0);
    for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) for (let k = 0; k < 4; k++) o[j * 4 + i] += a[k * 4 + i] * b[j * 4 + k];
    return o;
  }

  function shader(gl, type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }
  function program(gl, vs, fs) {
    const p = gl.createProgram();
    gl.attachShader(p, shader(gl, gl.VERTEX_SHADER, vs));
    gl.attachShader(p, shader(gl, gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }

  const MESH_VS = `#version 300 es
  in vec3 pos; in vec4 col; uniform mat4 mvp; out vec3 vpos; out vec3 vcol;
  void main() { vpos = pos; vcol = col.rgb; gl_Position = mvp * vec4(pos, 1.0); }`;
  const MESH_FS = `#version 300 es
  precision highp float; in vec3 vpos; in vec3 vcol; out vec4 frag;
  void main() {
    vec3 n = normalize(cross(dFdx(vpos), dFdy(vpos)));
    float shade = 0.35 + 0.65 * abs(dot(n, normalize(vec3(0.35, 0.55, 0.76))));
    frag = vec4(vcol * shade, 1.0);
  }`;
  const LINE_VS = `#version 300 es
  in vec3 pos; uniform mat4 mvp; void main() { gl_Position = mvp * vec4(pos, 1.0); }`;
  const LINE_FS = `#version 300 es
  precision highp float; uniform vec3 color; out vec4 frag; void main() { frag = vec4(color, 1.0); }`;

  function local(x, y, z) {
    const o = view.meta.mesh_offset;
    return [x - o[0], y - o[1], z];
  }

  function lineBuffer(points) {
    const gl = view.gl;
    const buf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(points.flat()), gl.STATIC_DRAW);
    return { buf, n: points.length };
  }

  function draw() {
    const gl = view.gl;
    if (!gl || !view.mesh) return;
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.clearColor(0.96, 0.96, 0.95, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    const eye = [view.dist * Math.cos(view.el) * Math.cos(view.az), view.dist * Math.cos(view.el) * Math.sin(view.az),
      view.dist * Math.sin(view.el)];
    const mvp = mul(perspective(0.8, canvas.width / canvas.height, 0.1, 10 * view.dist + 100),
      lookAt(eye, [0, 0, 0], [0, 0, 1]));
    gl.enable(gl.DEPTH_TEST);
    const m = view.mesh;
    gl.useProgram(m.prog);
    gl.uniformMatrix4fv(m.mvp, false, mvp);
    gl.bindVertexArray(m.vao);
    gl.drawElements(gl.TRIANGLES, m.count, gl.UNSIGNED_INT, 0);
    gl.bindVertexArray(null);
    // lines on top of the walls
    gl.disable(gl.DEPTH_TEST);
    gl.useProgram(view.lineProg);
    gl.uniformMatrix4fv(view.lineMvp, false, mvp);
    const lines = (obj, color, mode) => {
      if (!obj) return;
      gl.uniform3fv(view.lineColor, color);
      gl.bindBuffer(gl.ARRAY_BUFFER, obj.buf);
      gl.enableVertexAttribArray(view.linePos);
      gl.vertexAttribPointer(view.linePos, 3, gl.FLOAT, false, 0, 0);
      gl.drawArrays(mode, 0, obj.n);
    };
    lines(view.path, [0.86, 0.12, 0.12], gl.TRIANGLE_STRIP);
    lines(view.ends && view.ends.start, [0.12, 0.24, 0.9], gl.LINES);
    lines(view.ends && view.ends.goal, [0.12, 0.7, 0.16], gl.LINES);
    lines(view.pose, [1.0, 0.6, 0.0], gl.LINES);
    view.frames = (view.frames || 0) + 1;
  }

  function setPath(doc) {
    if (!view.gl) return;
    if (!doc || !doc.path || !doc.path.length) { view.path = view.ends = view.pose = null; draw(); return; }
    // the path as a ribbon on the floor (WebGL draws lines one pixel wide)
    const w = Math.max(0.12, 0.006 * view.dist), strip = [];
    for (let i = 0; i < doc.path.length; i++) {
      const a = doc.path[Math.max(0, i - 1)], b = doc.path[Math.min(doc.path.length - 1, i + 1)];
      const dx = b[0] - a[0], dy = b[1] - a[1], l = Math.hypot(dx, dy) || 1;
      const [x, y] = doc.path[i], nx = -dy / l * w / 2, ny = dx / l * w / 2;
      strip.push(local(x + nx, y + ny, 0.05), local(x - nx, y - ny, 0.05));
    }
    view.path = lineBuffer(strip);
    const post = (x, y) => [local(x, y, 0), local(x, y, 1.5)];
    view.ends = { start: lineBuffer(post(doc.start[0], doc.start[1])), goal: lineBuffer(post(doc.goal[0], doc.goal[1])) };
    draw();
  }

  function setPose(st) {
    if (!view.gl || !st) return;
    // the camera as a pyramid: centre at the camera height, a far rectangle 0.6 m ahead
    const ds = view.meta.dataset, h = ds.camera_height, d = 0.6;
    const tx = Math.tan(ds.fov_deg * Math.PI / 360) * d, ty = tx * ds.height / ds.width;
    const c = Math.cos(st.yaw), s = Math.sin(st.yaw);
    const at = (fwd, right, up) => local(st.x + fwd * c + right * s, st.y + fwd * s - right * c, h + up);
    const o = at(0, 0, 0);
    const k = [at(d, -tx, ty), at(d, tx, ty), at(d, tx, -ty), at(d, -tx, -ty)];
    const seg = [];
    for (let i = 0; i < 4; i++) seg.push(o, k[i], k[i], k[(i + 1) % 4]);
    seg.push(local(st.x, st.y, 0), o);
    view.pose = lineBuffer(seg);
    draw();
  }

  async function load() {
    button.disabled = true;
    note.textContent = "loading the mesh\u2026";
    try {
      const gl = canvas.getContext("webgl2", { antialias: true, preserveDrawingBuffer: true });
      if (!gl) throw new Error("this browser has no WebGL2");
      view.gl = gl;
      const r = await fetch("/api/area/" + encodeURIComponent(view.meta.area) + "/mesh.bin");
      if (!r.ok) throw new Error((await r.json()).error || r.statusText);
      const buf = await r.arrayBuffer();
      const head = new DataView(buf, 0, 16);
      const magic = String.fromCharCode(...new Uint8Array(buf, 0, 4));
      if (magic !== "INM1") throw new Error("unexpected mesh format");
      const nv = head.getUint32(4, true), ni = head.getUint32(8, true), total = head.getUint32(12, true);
      const pos = new Float32Array(buf, 16, nv * 3);
      const col = new Uint8Array(buf, 16 + nv * 12, nv * 4);
      const idx = new Uint32Array(buf.slice(16 + nv * 16, 16 + nv * 16 + ni * 4));
      const prog = program(gl, MESH_VS, MESH_FS);
      const vao = gl.createVertexArray();
      gl.bindVertexArray(vao);
      const vb = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, vb);
      gl.bufferData(gl.ARRAY_BUFFER, pos, gl.STATIC_DRAW);
      const lp = gl.getAttribLocation(prog, "pos");
      gl.enableVertexAttribArray(lp);
      gl.vertexAttribPointer(lp, 3, gl.FLOAT, false, 0, 0);
      const cb = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, cb);
      gl.bufferData(gl.ARRAY_BUFFER, col, gl.STATIC_DRAW);
      const lc = gl.getAttribLocation(prog, "col");
      gl.enableVertexAttribArray(lc);
      gl.vertexAttribPointer(lc, 4, gl.UNSIGNED_BYTE, true, 0, 0);
      const ib = gl.createBuffer();
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
      gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, idx, gl.STATIC_DRAW);
      gl.bindVertexArray(null);
      view.mesh = { prog, vao, count: ni, mvp: gl.getUniformLocation(prog, "mvp") };
      view.lineProg = program(gl, LINE_VS, LINE_FS);
      view.linePos = gl.getAttribLocation(view.lineProg, "pos");
      view.lineMvp = gl.getUniformLocation(view.lineProg, "mvp");
      view.lineColor = gl.getUniformLocation(view.lineProg, "color");
      const ext = view.meta.extent;
      view.dist = 1.0 * Math.hypot(ext[1] - ext[0], ext[3] - ext[2]);
      note.textContent = `${(ni / 3).toLocaleString()} of ${total.toLocaleString()} faces (no ceilings); ` +
        "drag to orbit, wheel to zoom";
      canvas.hidden = false;
      view.ready = true;
      if (window.indoornavState && window.indoornavState.result) {
        setPath(window.indoornavState.result);
        const st = window.indoornavState;
        if (st.result.keyframes.length) setPose(st.result.steps[st.result.keyframes[st.frame]]);
      }
      draw();
    } catch (e) {
      view.error = String(e.message || e);
      note.textContent = "no 3D view: " + view.error;
      button.disabled = false;
    }
  }

  let drag = null;
  canvas.addEventListener("mousedown", (e) => { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", (e) => {
    if (!drag) return;
    view.az -= (e.clientX - drag[0]) * 0.01;
    view.el = Math.max(0.05, Math.min(1.55, view.el + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.dist *= Math.exp(e.deltaY * 0.001);
    draw();
  }, { passive: false });

  document.addEventListener("indoornav:meta", (e) => {
    view.meta = e.detail;
    if (!e.detail.has_mesh) { button.disabled = true; note.textContent = "no mesh for this area (run the scenes stage)"; }
  });
  document.addEventListener("indoornav:path", (e) => setPath(e.detail));
  document.addEventListener("indoornav:pose", (e) => setPose(e.detail));
  button.addEventListener("click", load);
})();
