// mrtool view: the page's runtime (WebGL2). Reads the embedded scene (#mr-data), builds the
// texture atlases the shader expects (meta_relief.frag's header), and draws on demand.
// View parameters come from the URL fragment (docs/runtime.md), so a test or a user can fix a view:
//   #eye=X,Y,Z&target=X,Y,Z&up=X,Y,Z&fov=DEG&light=X,Y,Z (or az=DEG&el=DEG)&ds=S&tile=T
//    &ao=0|1&shadows=0|1&search=exact|linear&steps=N&refine=N&L1=wn,wd,tile&ui=0
"use strict";
(function () {
  const MAX_LAYERS = 4, MAX_LEVELS = 16;
  const F = Math.fround;
  const status = document.getElementById("status");
  function fail(msg) {
    document.title = "mrtool view: error";
    const e = document.getElementById("error");
    e.textContent = msg;
    e.style.display = "block";
    throw new Error(msg);
  }

  // ---------------------------------------------------------------- data
  const scene = JSON.parse(document.getElementById("mr-data").textContent);
  function decode(blob) {
    const bin = atob(blob.b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    let a;
    if (blob.dtype === "u1") a = bytes;
    else if (blob.dtype === "u2") a = new Uint16Array(bytes.buffer);
    else if (blob.dtype === "u4") a = new Uint32Array(bytes.buffer);
    else if (blob.dtype === "f4") a = new Float32Array(bytes.buffer);
    else fail("unknown data type " + blob.dtype);
    if (blob.scale === undefined) return a;
    const out = new Float32Array(a.length);
    const s = blob.scale;
    for (let i = 0; i < a.length; i++) out[i] = F(a[i] / s);
    return out;
  }

  // Box pyramid (2 x 2 means; an odd last row or column is averaged with its own copy), as
  // mrtool.preview.relief.box_pyramid: returns [{w, h, c, data}]
  function boxPyramid(data, w, h, c) {
    const lv = [{ w, h, c, data }];
    while (w > 1 || h > 1) {
      const nw = (w + 1) >> 1, nh = (h + 1) >> 1;
      const out = new Float32Array(nw * nh * c);
      for (let y = 0; y < nh; y++) {
        const y0 = 2 * y, y1 = Math.min(2 * y + 1, h - 1);
        for (let x = 0; x < nw; x++) {
          const x0 = 2 * x, x1 = Math.min(2 * x + 1, w - 1);
          for (let k = 0; k < c; k++) {
            const a = data[(y0 * w + x0) * c + k], b = data[(y1 * w + x0) * c + k];
            const cc = data[(y0 * w + x1) * c + k], d = data[(y1 * w + x1) * c + k];
            out[(y * nw + x) * c + k] = F(0.25 * F(F(F(a + b) + cc) + d));
          }
        }
      }
      data = out; w = nw; h = nh;
      lv.push({ w, h, c, data });
    }
    return lv;
  }

  // Minimum-depth pyramid of the bilinear depth field (mrtool.preview.relief.max_mip)
  function minPyramid(depth, w, h) {
    const cell = new Float32Array(w * h);
    for (let y = 0; y < h; y++) {
      const y1 = y + 1 === h ? 0 : y + 1;
      for (let x = 0; x < w; x++) {
        const x1 = x + 1 === w ? 0 : x + 1;
        cell[y * w + x] = Math.min(depth[y * w + x], depth[y * w + x1], depth[y1 * w + x], depth[y1 * w + x1]);
      }
    }
    const lv = [{ w, h, c: 1, data: cell }];
    let data = cell;
    while (w > 1 || h > 1) {
      const nw = (w + 1) >> 1, nh = (h + 1) >> 1;
      const out = new Float32Array(nw * nh);
      for (let y = 0; y < nh; y++) {
        const y0 = 2 * y, y1 = Math.min(2 * y + 1, h - 1);
        for (let x = 0; x < nw; x++) {
          const x0 = 2 * x, x1 = Math.min(2 * x + 1, w - 1);
          out[y * nw + x] = Math.min(data[y0 * w + x0], data[y1 * w + x0], data[y0 * w + x1], data[y1 * w + x1]);
        }
      }
      data = out; w = nw; h = nh;
      lv.push({ w, h, c: 1, data });
    }
    return lv;
  }

  // Atlas layout: level 0 at (0, 0), levels 1.. stacked in a column to its right.
  function layout(levels, oy) {
    const rects = [];
    let y = 0;
    for (let k = 0; k < levels.length; k++) {
      const L = levels[k];
      if (k === 0) rects.push([0, oy, L.w, L.h]);
      else { rects.push([levels[0].w, oy + y, L.w, L.h]); y += L.h; }
    }
    const w = levels[0].w + (levels.length > 1 ? levels[1].w : 0);
    return { rects, w, h: Math.max(levels[0].h, y) };
  }

  function blit(dst, dw, c, L, r) {
    for (let y = 0; y < L.h; y++) {
      dst.set(L.data.subarray(y * L.w * c, (y + 1) * L.w * c), ((r[1] + y) * dw + r[0]) * c);
    }
  }

  // ---------------------------------------------------------------- GL
  const canvas = document.getElementById("view");
  const gl = canvas.getContext("webgl2", { antialias: false, alpha: false, depth: true,
                                           preserveDrawingBuffer: true, premultipliedAlpha: false });
  if (!gl) fail("WebGL2 is not available in this browser");
  const maxTex = gl.getParameter(gl.MAX_TEXTURE_SIZE);

  function texture(unit, internal, format, w, h, data) {
    if (w > maxTex || h > maxTex) fail(`a ${w}x${h} texture atlas exceeds this GPU's limit (${maxTex})`);
    const t = gl.createTexture();
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texImage2D(gl.TEXTURE_2D, 0, internal, w, h, 0, format, gl.FLOAT, data);
    for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, p, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    return t;
  }

  function srgbToLinear(c) {
    c = Math.min(Math.max(c, 0), 1);
    return F(c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4));
  }

  const t0 = performance.now();
  const layers = scene.layers.map((ly, i) => {
    const w = ly.width, h = ly.height;
    // RGBA in [0, 1]: (n + 1) / 2, AO, depth; a layer whose pixels are an earlier one's names it
    const px = decode(ly.pixels_of === undefined ? ly.pixels : scene.layers[ly.pixels_of].pixels);
    const n = w * h;
    const shade = new Float32Array(n * 4), depth = new Float32Array(n);
    for (let p = 0; p < n; p++) {
      shade[4 * p] = F(F(px[4 * p] * 2) - 1);
      shade[4 * p + 1] = F(F(px[4 * p + 1] * 2) - 1);
      shade[4 * p + 2] = px[4 * p + 2];
      depth[p] = Math.min(Math.max(px[4 * p + 3], 0), 1);
    }
    const sl = boxPyramid(shade, w, h, 4);
    const sa = layout(sl, 0);
    const sdata = new Float32Array(sa.w * sa.h * 4);
    sl.forEach((L, k) => blit(sdata, sa.w, 4, L, sa.rects[k]));
    const ml = minPyramid(depth, w, h);
    const ma = layout(ml, h);
    const dw = Math.max(w, ma.w), dh = h + ma.h;
    const ddata = new Float32Array(dw * dh);
    blit(ddata, dw, 1, { w, h, c: 1, data: depth }, [0, 0, w, h]);
    ml.forEach((L, k) => blit(ddata, dw, 1, L, ma.rects[k]));
    if (ml.length + 1 > MAX_LEVELS) fail(`layer ${i}: ${w}x${h} has too many levels`);
    texture(i, gl.R32F, gl.RED, dw, dh, ddata);
    texture(MAX_LAYERS + i, gl.RGBA32F, gl.RGBA, sa.w, sa.h, sdata);
    let dmin = 1;
    for (let p = 0; p < n; p++) dmin = Math.min(dmin, depth[p]);
    return Object.assign({}, ly, { drects: [[0, 0, w, h]].concat(ma.rects), srects: sa.rects, dmin });
  });
  for (let i = layers.length; i < MAX_LAYERS; i++) {  // unused units: 1 x 1 dummies
    texture(i, gl.R32F, gl.RED, 1, 1, new Float32Array(1));
    texture(MAX_LAYERS + i, gl.RGBA32F, gl.RGBA, 1, 1, new Float32Array(4));
  }
  let colorRects;
  {
    const c = scene.color;
    const w = c.width, h = c.height, nc = c.channels;
    const px = decode(c.pixels);
    const lin = new Float32Array(w * h * 4);
    for (let p = 0; p < w * h; p++) {
      for (let k = 0; k < 3; k++) {
        const v = px[p * nc + (nc < 3 ? 0 : k)];
        lin[4 * p + k] = c.linear ? v : srgbToLinear(v);
      }
      lin[4 * p + 3] = 1;
    }
    const cl = boxPyramid(lin, w, h, 4);
    const ca = layout(cl, 0);
    const cdata = new Float32Array(ca.w * ca.h * 4);
    cl.forEach((L, k) => blit(cdata, ca.w, 4, L, ca.rects[k]));
    texture(2 * MAX_LAYERS, gl.RGBA32F, gl.RGBA, ca.w, ca.h, cdata);
    colorRects = ca.rects;
  }

  const mesh = scene.mesh;
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  const attribs = ["position", "uv", "tangent", "bitangent", "normal"];
  const attribNames = ["aPosition", "aUV", "aTangent", "aBitangent", "aNormal"];

  function compile(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) fail("shader compile error: " + gl.getShaderInfoLog(s));
    return s;
  }
  const prog = gl.createProgram();
  gl.attachShader(prog, compile(gl.VERTEX_SHADER, document.getElementById("mr-vert").textContent.trim()));
  gl.attachShader(prog, compile(gl.FRAGMENT_SHADER, document.getElementById("mr-frag").textContent.trim()));
  gl.linkProgram(prog);
  if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) fail("shader link error: " + gl.getProgramInfoLog(prog));
  gl.useProgram(prog);
  attribs.forEach((name, k) => {
    const loc = gl.getAttribLocation(prog, attribNames[k]);
    const data = decode(mesh[name]);
    const b = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    if (loc >= 0) {
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, name === "uv" ? 2 : 3, gl.FLOAT, false, 0, 0);
    }
  });
  const ibuf = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibuf);
  const indices = decode(mesh.triangles);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, indices, gl.STATIC_DRAW);
  const nIndex = indices.length;

  const U = {};
  const nu = gl.getProgramParameter(prog, gl.ACTIVE_UNIFORMS);
  for (let i = 0; i < nu; i++) {
    const info = gl.getActiveUniform(prog, i);
    const name = info.name.replace(/\[0\]$/, "");
    U[name] = gl.getUniformLocation(prog, info.name);
  }
  function set(name, fn, v) { if (U[name] !== undefined && U[name] !== null) gl[fn](U[name], v); }
  for (let i = 0; i < MAX_LAYERS; i++) {
    set("uDepth" + i, "uniform1i", i);
    set("uShade" + i, "uniform1i", MAX_LAYERS + i);
  }
  set("uColor", "uniform1i", 2 * MAX_LAYERS);
  {
    const dr = new Int32Array(4 * MAX_LAYERS * MAX_LEVELS), sr = new Int32Array(4 * MAX_LAYERS * MAX_LEVELS);
    const dc = new Int32Array(MAX_LAYERS), sc = new Int32Array(MAX_LAYERS);
    layers.forEach((ly, i) => {
      ly.drects.forEach((r, k) => dr.set(r, 4 * (i * MAX_LEVELS + k)));
      ly.srects.slice(0, MAX_LEVELS).forEach((r, k) => sr.set(r, 4 * (i * MAX_LEVELS + k)));
      dc[i] = ly.drects.length;
      sc[i] = Math.min(ly.srects.length, MAX_LEVELS);
    });
    set("uDRect", "uniform4iv", dr);
    set("uSRect", "uniform4iv", sr);
    set("uDCount", "uniform1iv", dc);
    set("uSCount", "uniform1iv", sc);
    const cr = new Int32Array(4 * MAX_LEVELS);
    colorRects.slice(0, MAX_LEVELS).forEach((r, k) => cr.set(r, 4 * k));
    set("uCRect", "uniform4iv", cr);
    set("uCCount", "uniform1i", Math.min(colorRects.length, MAX_LEVELS));
    const sh = scene.shading;
    set("uAmbient", "uniform1f", sh.ambient);
    set("uDiffuse", "uniform1f", sh.diffuse);
    set("uSpecular", "uniform1f", sh.specular);
    set("uShininess", "uniform1f", sh.shininess);
    set("uShadowBias", "uniform1f", sh.shadow_bias);
    set("uMinCos", "uniform1f", sh.min_cos);
  }
  const prepMs = performance.now() - t0;

  // ---------------------------------------------------------------- vectors and camera
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => Math.sqrt(dot(a, a));
  const unit = (a) => mul(a, 1 / norm(a));

  // mrtool.preview.camera: default framing, default up, default light
  function defaultUp(eye, target) {
    const f = unit(sub(target, eye));
    return Math.abs(f[2]) > scene.camera.up_parallel_cos ? [0, 1, 0] : [0, 0, 1];
  }
  function defaultEye(target, fov, w, h) {
    const cam = scene.camera;
    const view = unit(cam.view_dir);
    const half = fov * Math.PI / 360;
    const halfMin = Math.min(half, Math.atan(Math.tan(half) * w / h));
    let dist = cam.radius / Math.sin(halfMin) / cam.frame_fill;
    if (cam.plane) dist *= cam.plane_dist_factor;
    return add(target, mul(view, dist));
  }
  function basis(eye, target, up) {
    const f = unit(sub(target, eye));
    const r = unit(cross(f, up));
    return [r, cross(r, f), f];
  }
  function defaultLight(eye, target, up) {
    const [, u, f] = basis(eye, target, up);
    const [lx, lb, lz] = scene.camera.light_camera;
    const z = [0, 0, 1];
    let fh = sub(f, mul(z, dot(f, z)));
    if (norm(fh) < 1e-6) fh = f[2] < 0 ? mul(u, -1) : u;
    fh = unit(fh);
    const rh = cross(fh, z);
    return unit(add(add(mul(rh, lx), mul(fh, -lb)), mul(z, lz)));
  }

  // ---------------------------------------------------------------- state from the fragment
  const st = {
    eye: null, target: scene.camera.centre.slice(), up: null, fov: scene.camera.fov,
    light: null, ds: null, tile: scene.tile, ao: scene.ao, shadows: scene.shadows,
    search: scene.search, steps: scene.steps, refine: scene.refine, ui: true, bg: null, cost: false,
    wn: layers.map((l) => l.wn), wd: layers.map((l) => l.wd), ltile: layers.map((l) => l.tile),
  };
  for (const k of ["eye", "target", "up", "light", "ds"]) if (scene.initial[k] !== undefined) st[k] = scene.initial[k];
  const vec = (s) => { const v = s.split(",").map(Number); return v.length === 3 && v.every(isFinite) ? v : null; };
  function readFragment() {
    const q = new URLSearchParams(location.hash.replace(/^#/, ""));
    if (q.has("cost")) st.cost = q.get("cost") !== "0";  // texel fetches per fragment instead of colour
    if (q.has("bg")) st.bg = vec(q.get("bg"));  // background colour, sRGB in [0, 1] (tests: a coverage mask)
    for (const k of ["eye", "target", "up", "light"]) if (q.has(k)) st[k] = vec(q.get(k)) || st[k];
    // what the command refuses (mrtool.preview.camera), a typed fragment must not break the page
    // with: a zero up or light, an eye at the target, an up along the view, a field of view outside
    // the camera's range; such a value is passed over
    for (const k of ["up", "light"]) if (st[k] && norm(st[k]) === 0) st[k] = null;
    if (st.eye && norm(sub(st.eye, st.target)) < 1e-12) st.eye = null;
    if (st.eye && st.up && norm(cross(unit(sub(st.target, st.eye)), unit(st.up))) < 1e-9) st.up = null;
    for (const k of ["fov", "ds", "tile"]) if (q.has(k) && isFinite(+q.get(k)) && +q.get(k) > 0) st[k] = +q.get(k);
    const [fovLo, fovHi] = scene.camera.fov_range;
    if (!(st.fov >= fovLo && st.fov <= fovHi)) st.fov = scene.camera.fov;
    for (const k of ["steps", "refine"]) if (q.has(k)) st[k] = Math.max(k === "steps" ? 1 : 0, Math.round(+q.get(k)) || 0);
    for (const k of ["ao", "shadows", "ui"]) if (q.has(k)) st[k] = q.get(k) !== "0";
    if (q.has("search")) st.search = q.get("search") === "linear" ? "linear" : "exact";
    if (q.has("az") || q.has("el")) {
      const az = (+q.get("az") || 0) * Math.PI / 180, el = (+q.get("el") || 45) * Math.PI / 180;
      st.light = [Math.cos(el) * Math.cos(az), Math.cos(el) * Math.sin(az), Math.sin(el)];
    }
    layers.forEach((_, i) => {
      if (!q.has("L" + i)) return;
      const v = q.get("L" + i).split(",").map(Number);
      if (v.length === 3 && v.every((x) => isFinite(x) && x >= 0) && v[2] > 0) {
        [st.wn[i], st.wd[i], st.ltile[i]] = v;
      }
    });
  }
  readFragment();

  // The stack's depth scale and Eq. 2 weights, as mrtool.preview.render._stack_depth (combine's
  // rule): u_i = wd_i / max wd, S = sum u_i S_i, weight u_i S_i / S.
  function stackDepth() {
    const baseDs = layers[0].depth_scale;
    const deep = layers.map((l, i) => i).filter((i) => layers[i].has_depth && st.wd[i] > 0);
    if (!deep.length) return { S: baseDs, own: [] };
    const wdMax = Math.max(...deep.map((i) => st.wd[i]));
    const own = deep.map((i) => [i, (st.wd[i] / wdMax) * (layers[i].depth_scale || baseDs || scene.fallback_depth_scale)]);
    if (!baseDs && !deep.every((i) => layers[i].depth_scale)) return { S: null, own };
    return { S: own.reduce((a, [, w]) => a + w, 0), own };
  }

  function draw() {
    const w = canvas.width, h = canvas.height;
    const target = st.target;
    const eye = st.eye || defaultEye(target, st.fov, w, h);
    const up = st.up ? unit(st.up) : defaultUp(eye, target);
    if (!st.eye) st.eye = eye;
    if (!st.light) st.light = defaultLight(eye, target, up);
    const { S, own } = stackDepth();
    if (st.ds === null) st.ds = S || scene.fallback_depth_scale;
    const k = S ? st.ds / S : 1;
    const tot = own.reduce((a, [, v]) => a + v, 0);
    const dl = new Int32Array(MAX_LAYERS), dwt = new Float32Array(MAX_LAYERS), dt = new Float32Array(MAX_LAYERS);
    let dlow = 0;
    own.forEach(([i, v], j) => { dl[j] = i; dwt[j] = v / tot; dt[j] = st.ltile[i]; dlow += (v / tot) * layers[i].dmin; });
    set("uNumD", "uniform1i", own.length);
    set("uDLayer", "uniform1iv", dl);
    set("uDWt", "uniform1fv", dwt);
    set("uDTile", "uniform1fv", dt);
    set("uDLow", "uniform1f", dlow);
    // shading stack (mrtool.preview.render._shade_stack): Eq. 1 weights over the layers with normals
    const wnTot = layers.reduce((a, l, i) => a + (l.has_normal ? st.wn[i] : 0), 0);
    const sl = new Int32Array(MAX_LAYERS), swn = new Float32Array(MAX_LAYERS);
    const stl = new Float32Array(MAX_LAYERS), sao = new Float32Array(MAX_LAYERS);
    let ns = 0;
    layers.forEach((l, i) => {
      const hasN = l.has_normal && st.wn[i] > 0;
      const hasAO = st.ao && l.has_ao && l.has_depth && st.wd[i] > 0;
      if (!(hasN || hasAO)) return;
      sl[ns] = i; swn[ns] = hasN && wnTot > 0 ? st.wn[i] / wnTot : 0; stl[ns] = st.ltile[i]; sao[ns] = hasAO ? 1 : 0;
      ns++;
    });
    set("uNumS", "uniform1i", ns);
    set("uSLayer", "uniform1iv", sl);
    set("uSWn", "uniform1fv", swn);
    set("uSTile", "uniform1fv", stl);
    set("uSAO", "uniform1fv", sao);
    set("uEye", "uniform3fv", new Float32Array(eye));
    set("uLight", "uniform3fv", new Float32Array(unit(st.light)));
    set("uDepthScale", "uniform1f", st.ds);
    set("uK", "uniform1f", k);
    set("uTile", "uniform1f", st.tile);
    set("uSearch", "uniform1i", st.search === "linear" ? 1 : 0);
    set("uSteps", "uniform1i", st.steps);
    set("uRefine", "uniform1i", st.refine);
    set("uShadows", "uniform1i", st.shadows ? 1 : 0);
    set("uAO", "uniform1i", st.ao ? 1 : 0);
    set("uCost", "uniform1i", st.cost ? 1 : 0);
    // projection * view; the pinhole of mrtool.preview.camera (vertical fov, square pixels)
    const [r, u, f] = basis(eye, target, up);
    const dist = norm(sub(scene.camera.centre, eye));
    const rad = scene.camera.radius;
    const far = dist + 2 * rad;
    const near = Math.max(dist - 1.5 * rad, far * 1e-4);
    const ty = Math.tan(st.fov * Math.PI / 360), tx = ty * w / h;
    const A = -(far + near) / (far - near), Bz = -2 * far * near / (far - near);
    // column-major; view rows: r, u, -f
    const V = [r, u, mul(f, -1)];
    const m = new Float32Array(16);
    const P = [1 / tx, 1 / ty, A];
    for (let c = 0; c < 3; c++) {
      m[4 * c + 0] = P[0] * V[0][c];
      m[4 * c + 1] = P[1] * V[1][c];
      m[4 * c + 2] = A * V[2][c];
      m[4 * c + 3] = -V[2][c];
    }
    const tr = [-dot(V[0], eye), -dot(V[1], eye), -dot(V[2], eye)];
    m[12] = P[0] * tr[0];
    m[13] = P[1] * tr[1];
    m[14] = A * tr[2] + Bz;
    m[15] = -tr[2];
    gl.uniformMatrix4fv(U.uViewProj, false, m);
    gl.viewport(0, 0, w, h);
    const bg = st.bg || [scene.background_srgb, scene.background_srgb, scene.background_srgb];
    gl.clearColor(bg[0], bg[1], bg[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    gl.disable(gl.CULL_FACE);
    const ta = performance.now();
    gl.drawElements(gl.TRIANGLES, nIndex, gl.UNSIGNED_INT, 0);
    const px = new Uint8Array(4);
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);  // waits for the GPU
    const ms = performance.now() - ta;
    const err = gl.getError();
    if (err) fail("WebGL error " + err);
    status.textContent = `${w}x${h}  frame ${ms.toFixed(1)} ms  (setup ${prepMs.toFixed(0)} ms)  depth scale ${st.ds.toFixed(4)}`;
    document.title = "mrtool view: ready";
    syncUI();
  }

  // ---------------------------------------------------------------- UI
  const panel = document.getElementById("panel");
  if (window.innerWidth < 900) panel.open = false;  // a small window: the panel starts folded
  let dirty = true;
  function request() { if (!dirty) { dirty = true; requestAnimationFrame(frame); } }
  function frame() { dirty = false; resize(); draw(); }
  function resize() {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  }
  function slider(label, min, max, stepv, get, setv) {
    const row = document.createElement("label");
    const out = document.createElement("span");
    const inp = document.createElement("input");
    Object.assign(inp, { type: "range", min, max, step: stepv });
    row.append(label + " ", inp, out);
    inp.addEventListener("input", () => { setv(+inp.value); request(); });
    panel.append(row);
    return () => { inp.value = get(); out.textContent = " " + (+get()).toPrecision(3); };
  }
  function toggle(label, get, setv) {
    const row = document.createElement("label");
    const inp = document.createElement("input");
    inp.type = "checkbox";
    row.append(inp, " " + label);
    inp.addEventListener("change", () => { setv(inp.checked); request(); });
    panel.append(row);
    return () => { inp.checked = get(); };
  }
  const syncs = [];
  const S0 = stackDepth().S || scene.fallback_depth_scale;
  syncs.push(slider("depth scale", 0, 4 * S0, S0 / 100, () => st.ds, (v) => { st.ds = Math.max(v, 1e-6); }));
  const lightAngles = () => {
    const l = unit(st.light);
    return [Math.atan2(l[1], l[0]) * 180 / Math.PI, Math.asin(Math.max(-1, Math.min(1, l[2]))) * 180 / Math.PI];
  };
  const setLight = (az, el) => {
    const a = az * Math.PI / 180, e = el * Math.PI / 180;
    st.light = [Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)];
  };
  syncs.push(slider("light azimuth", -180, 180, 1, () => lightAngles()[0], (v) => setLight(v, lightAngles()[1])));
  syncs.push(slider("light elevation", -10, 90, 1, () => lightAngles()[1], (v) => setLight(lightAngles()[0], v)));
  layers.forEach((l, i) => {
    const name = i === 0 ? "base" : "layer " + i;
    syncs.push(slider(name + " wn", 0, 2, 0.01, () => st.wn[i], (v) => { st.wn[i] = v; }));
    syncs.push(slider(name + " wd", 0, 2, 0.01, () => st.wd[i], (v) => { st.wd[i] = v; }));
    syncs.push(slider(name + " tile", 0.25, 32, 0.25, () => st.ltile[i], (v) => { st.ltile[i] = v; }));
  });
  syncs.push(toggle("shadows", () => st.shadows, (v) => { st.shadows = v; }));
  syncs.push(toggle("ambient occlusion", () => st.ao, (v) => { st.ao = v; }));
  syncs.push(toggle("exact search (else linear)", () => st.search === "exact", (v) => { st.search = v ? "exact" : "linear"; }));
  syncs.push(slider("linear steps", 1, 128, 1, () => st.steps, (v) => { st.steps = v; }));
  function syncUI() {
    syncs.forEach((f) => f());
    panel.style.display = st.ui ? "block" : "none";
    status.style.display = st.ui ? "block" : "none";
  }

  // orbit: drag turns the eye around the target (up kept), the wheel moves it closer or away
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointerup", () => { drag = null; });
  // orbit: a drag of (dx, dy) pixels turns the eye about the up vector through the target by
  // -dx / 100 radians and raises it by dy / 100 radians (kept within 83 degrees of the horizon)
  function orbit(dx, dy) {
    const up = st.up ? unit(st.up) : defaultUp(st.eye, st.target);
    let v = sub(st.eye, st.target);
    const a = -dx * 0.01;
    const c = Math.cos(a), s = Math.sin(a);
    v = add(add(mul(v, c), mul(cross(up, v), s)), mul(up, dot(up, v) * (1 - c)));  // Rodrigues
    const rad = norm(v);
    let el = Math.asin(Math.max(-1, Math.min(1, dot(unit(v), up))));
    el = Math.max(-1.45, Math.min(1.45, el + dy * 0.01));
    const hz = unit(sub(v, mul(up, dot(v, up))));
    st.eye = add(st.target, mul(add(mul(hz, Math.cos(el)), mul(up, Math.sin(el))), rad));
  }
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag[0], dy = e.clientY - drag[1];
    drag = [e.clientX, e.clientY];
    orbit(dx, dy);
    request();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const v = sub(st.eye, st.target);
    st.eye = add(st.target, mul(v, Math.exp(e.deltaY * 0.001)));
    request();
  }, { passive: false });
  window.addEventListener("resize", request);
  window.addEventListener("hashchange", () => { readFragment(); request(); });
  dirty = false;
  frame();
  // #drag=DX,DY: a mouse drag of that many pixels at load, through the mouse's own code (tests)
  const dragFrag = new URLSearchParams(location.hash.replace(/^#/, "")).get("drag");
  if (dragFrag) {
    const [dx, dy] = dragFrag.split(",").map(Number);
    if (isFinite(dx) && isFinite(dy)) { orbit(dx, dy); frame(); }
  }
  // #bench=N: draw N more frames at once and report the mean time (GPU finished each time) in the
  // title, for benchmarks (`chromium --dump-dom`)
  const nBench = +(new URLSearchParams(location.hash.replace(/^#/, "")).get("bench") || 0);
  if (nBench > 0) {
    const tb = performance.now();
    for (let i = 0; i < nBench; i++) draw();
    const mean = (performance.now() - tb) / nBench;
    document.title = `mrtool view: ready, ${mean.toFixed(2)} ms a frame over ${nBench}`;
  }
})();
