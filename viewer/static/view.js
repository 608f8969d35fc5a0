// ndae view: a learnt svBRDF (or RGB) sequence in WebGL2. The flat view evaluates renderer/'s flash model per
// pixel: pinhole camera at z = 1 over the plane z = 0, a point light in the plane z = 1 with inverse-square
// falloff, normals from the height by central differences, Lambert + anisotropic GGX with separable Smith G1 and
// Schlick Fresnel, the learnt intensity, tone map clip(x, 1e-6, 1)^(1/2.2). Maps arrive as float16 blobs
// (view.json says the layout); nothing is fetched from outside this folder.

const FORMAT = "ndae-view";
const MAP_VIEWS = ["render", "diffuse", "specular", "roughness-u", "roughness-v", "normal", "height"];
const SPHERE_CAMERA_Z = 3.2; // the sphere (radius 1 at the origin) seen from (0, 0, 3.2)
const SPHERE_TAN_HALF_FOV = 0.36;
const SPHERE_REPEAT = 2; // the texture wraps twice around the equator and once from pole to pole

const $ = (id) => document.getElementById(id);

const VERTEX = `#version 300 es
void main() {
  vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}`;

// Shared by the flat and sphere programs: texel access, normals, the BRDF, shading and the map views.
const COMMON = `#version 300 es
precision highp float;
precision highp int;
precision highp sampler2D;
uniform sampler2D uA; // diffuse R, G, B, height
uniform sampler2D uB; // specular R, G, B, roughness u
uniform sampler2D uC; // roughness v
uniform int uSize;
uniform bool uWrap; // neighbours across the border: wrap (tiled, sphere) or clamp (one tile: edge padding)
uniform float uIntensity;
uniform float uExposure;
uniform int uMap;
uniform vec2 uHeightRange;
out vec4 outColor;
const float PI = 3.14159265358979;
const float ALPHA_MIN = 0.001;

ivec2 texelOf(ivec2 rc) { // (row, col) -> texelFetch coordinates (x = col, y = row; row 0 is the image's top)
  ivec2 q = uWrap ? ((rc % uSize) + uSize) % uSize : clamp(rc, ivec2(0), ivec2(uSize - 1));
  return ivec2(q.y, q.x);
}
float heightAt(ivec2 rc) { return texelFetch(uA, texelOf(rc), 0).a; }

// tangent-space normal: per-pixel central differences, +y up the image
vec3 normalAt(ivec2 rc) {
  float dhdx = (heightAt(rc + ivec2(0, 1)) - heightAt(rc - ivec2(0, 1))) * 0.5;
  float dhdy = (heightAt(rc - ivec2(1, 0)) - heightAt(rc + ivec2(1, 0))) * 0.5;
  return normalize(vec3(-dhdx, -dhdy, 1.0));
}

float ggxD(vec3 h, float au, float av) {
  if (h.z <= 0.0) return 0.0;
  float x = h.x / au, y = h.y / av;
  float s = x * x + y * y + h.z * h.z;
  return 1.0 / (PI * au * av * s * s);
}
float smithG1(vec3 v, float au, float av) {
  float z2 = max(v.z * v.z, 1e-12);
  float a2t2 = ((au * v.x) * (au * v.x) + (av * v.y) * (av * v.y)) / z2;
  return 2.0 / (1.0 + sqrt(1.0 + a2t2));
}
vec3 brdf(vec3 wi, vec3 wo, vec3 kd, vec3 ks, float au, float av) {
  if (wi.z <= 0.0 || wo.z <= 0.0) return vec3(0.0);
  au = clamp(au, ALPHA_MIN, 1.0);
  av = clamp(av, ALPHA_MIN, 1.0);
  vec3 h = wi + wo;
  h = h / max(length(h), 1e-12);
  float d = ggxD(h, au, av);
  float g = smithG1(wi, au, av) * smithG1(wo, au, av);
  vec3 f = ks + (1.0 - ks) * pow(1.0 - clamp(dot(wi, h), 0.0, 1.0), 5.0);
  return kd / PI + f * (d * g / (4.0 * max(wi.z, 1e-6) * max(wo.z, 1e-6)));
}

// linear radiance of texel rc at the surface point p with unit normal n; tx is the world direction of texture +u
vec3 shade(ivec2 rc, vec3 p, vec3 n, vec3 tx, vec3 light, vec3 camera, float intensity) {
  vec4 a = texelFetch(uA, texelOf(rc), 0);
  vec4 b = texelFetch(uB, texelOf(rc), 0);
  vec2 roughness = vec2(b.a, texelFetch(uC, texelOf(rc), 0).r);
  vec3 toLight = light - p;
  float d2 = dot(toLight, toLight);
  vec3 wi = normalize(toLight), wo = normalize(camera - p);
  vec3 t = normalize(tx - n * dot(n, tx));
  vec3 bt = cross(n, t);
  vec3 wiL = vec3(dot(wi, t), dot(wi, bt), dot(wi, n));
  vec3 woL = vec3(dot(wo, t), dot(wo, bt), dot(wo, n));
  return brdf(wiL, woL, a.rgb, b.rgb, roughness.x, roughness.y) * (max(wiL.z, 0.0) * intensity / d2);
}
vec3 tonemap(vec3 x) { return pow(clamp(x, 1e-6, 1.0), vec3(1.0 / 2.2)); }

// what the map views show: the values as the exported PNG maps store them
vec3 mapView(ivec2 rc, vec3 nTangent) {
  vec4 a = texelFetch(uA, texelOf(rc), 0);
  vec4 b = texelFetch(uB, texelOf(rc), 0);
  if (uMap == 1) return a.rgb;
  if (uMap == 2) return b.rgb;
  if (uMap == 3) return vec3(b.a);
  if (uMap == 4) return vec3(texelFetch(uC, texelOf(rc), 0).r);
  if (uMap == 5) return nTangent * 0.5 + 0.5;
  return vec3((a.a - uHeightRange.x) / max(uHeightRange.y - uHeightRange.x, 1e-12));
}
`;

const FLAT = COMMON + `
uniform int uTiles;
uniform vec2 uLight;
uniform float uHalfExtent;
uniform float uLightZ;
uniform vec3 uCamera;
void main() {
  int full = uSize * uTiles;
  int col = int(gl_FragCoord.x), row = full - 1 - int(gl_FragCoord.y);
  float x = ((float(col) + 0.5) / float(full) * 2.0 - 1.0) * uHalfExtent;
  float y = (1.0 - (float(row) + 0.5) / float(full) * 2.0) * uHalfExtent;
  ivec2 rc = ivec2(row % uSize, col % uSize);
  vec3 n = normalAt(rc);
  vec3 c;
  if (uMap == 0) {
    vec3 radiance = shade(rc, vec3(x, y, 0.0), n, vec3(1.0, 0.0, 0.0), vec3(uLight, uLightZ), uCamera, uIntensity);
    c = tonemap(radiance * exp2(uExposure));
  } else {
    c = mapView(rc, n);
  }
  outColor = vec4(clamp(c, 0.0, 1.0), 1.0);
}`;

const SPHERE = COMMON + `
uniform int uCanvas;
uniform vec2 uLight;
uniform float uCameraZ;
uniform float uTanHalf;
uniform float uRepeat;
void main() {
  int col = int(gl_FragCoord.x), row = uCanvas - 1 - int(gl_FragCoord.y);
  vec2 ndc = vec2((float(col) + 0.5) / float(uCanvas) * 2.0 - 1.0, 1.0 - (float(row) + 0.5) / float(uCanvas) * 2.0);
  vec3 o = vec3(0.0, 0.0, uCameraZ), d = normalize(vec3(ndc * uTanHalf, -1.0));
  float b = dot(o, d), disc = b * b - (dot(o, o) - 1.0);
  if (disc < 0.0) { outColor = vec4(0.11, 0.11, 0.12, 1.0); return; }
  vec3 p = o + d * (-b - sqrt(disc));
  float phi = atan(p.x, p.z), theta = acos(clamp(p.y, -1.0, 1.0));
  float u = fract((phi / (2.0 * PI) + 0.5) * uRepeat), v = theta / PI;
  ivec2 rc = ivec2(min(int(v * float(uSize)), uSize - 1), min(int(u * float(uSize)), uSize - 1));
  vec3 t = vec3(cos(phi), 0.0, -sin(phi));
  vec3 up = vec3(-sin(phi) * cos(theta), sin(theta), -cos(phi) * cos(theta));
  vec3 nt = normalAt(rc);
  vec3 n = normalize(nt.x * t + nt.y * up + nt.z * p);
  vec3 c;
  if (uMap == 0) {
    // the flash at the same offset from the camera as on the flat sample, as bright at the sphere's front
    float s = uCameraZ - 1.0;
    vec3 light = vec3(uLight * s, uCameraZ);
    c = tonemap(shade(rc, p, n, t, light, o, uIntensity * s * s) * exp2(uExposure));
  } else {
    c = mapView(rc, nt);
  }
  outColor = vec4(clamp(c, 0.0, 1.0), 1.0);
}`;

const IMAGE = `#version 300 es
precision highp float;
precision highp int;
uniform sampler2D uImage;
uniform int uSize;
uniform int uTiles;
out vec4 outColor;
void main() {
  int full = uSize * uTiles;
  int col = int(gl_FragCoord.x), row = full - 1 - int(gl_FragCoord.y);
  outColor = vec4(texelFetch(uImage, ivec2(col % uSize, row % uSize), 0).rgb, 1.0);
}`;

class ViewError extends Error {}

function showError(message) {
  const box = $("error");
  box.textContent = message;
  box.hidden = false;
}

async function fetchChecked(file, what) {
  let response;
  try {
    response = await fetch(file);
  } catch (e) {
    throw new ViewError(`${file}: cannot fetch ${what} (${e.message}); serve this folder over HTTP (ndae view --serve)`);
  }
  if (!response.ok) throw new ViewError(`${file}: missing ${what} (HTTP ${response.status})`);
  return response;
}

function checkManifest(m) {
  if (!m || m.format !== FORMAT) throw new ViewError(`view.json: not an ndae view manifest (format ${m && m.format})`);
  if (!Number.isInteger(m.format_version) || m.format_version > 1)
    throw new ViewError(`view.json: format version ${m.format_version} is not one this page reads`);
  if (!["svbrdf", "rgb"].includes(m.kind)) throw new ViewError(`view.json: unknown kind ${m.kind}`);
  if (!Number.isInteger(m.size) || m.size <= 0) throw new ViewError(`view.json: bad size ${m.size}`);
  if (!Array.isArray(m.frames) || !m.frames.length) throw new ViewError("view.json: no frames");
  return m;
}

// One WebGL2 context with its programs and the current frame's textures.
class Gpu {
  constructor(canvas, fragments) {
    const gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true, premultipliedAlpha: false });
    if (!gl) throw new ViewError("this browser has no WebGL2: ndae view needs it (any current Chrome, Firefox, Safari)");
    this.gl = gl;
    this.programs = Object.fromEntries(Object.entries(fragments).map(([k, src]) => [k, this.link(src)]));
    this.textures = [0, 1, 2].map(() => gl.createTexture());
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
  }

  link(fragment) {
    const gl = this.gl;
    const program = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, VERTEX], [gl.FRAGMENT_SHADER, fragment]]) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new ViewError(`shader: ${gl.getShaderInfoLog(s)}`);
      gl.attachShader(program, s);
    }
    gl.linkProgram(program);
    if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new ViewError(`shader: ${gl.getProgramInfoLog(program)}`);
    return program;
  }

  texture(unit, internal, format, type, size, data) {
    const gl = this.gl;
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(gl.TEXTURE_2D, this.textures[unit]);
    gl.texImage2D(gl.TEXTURE_2D, 0, internal, size, size, 0, format, type, data);
    for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, p, gl.NEAREST);
    for (const p of [gl.TEXTURE_WRAP_S, gl.TEXTURE_WRAP_T]) gl.texParameteri(gl.TEXTURE_2D, p, gl.REPEAT);
  }

  uploadMaps(size, halves) {
    const gl = this.gl, n = size * size;
    this.texture(0, gl.RGBA16F, gl.RGBA, gl.HALF_FLOAT, size, halves.subarray(0, 4 * n));
    this.texture(1, gl.RGBA16F, gl.RGBA, gl.HALF_FLOAT, size, halves.subarray(4 * n, 8 * n));
    this.texture(2, gl.R16F, gl.RED, gl.HALF_FLOAT, size, halves.subarray(8 * n, 9 * n));
  }

  uploadImage(bitmap) {
    const gl = this.gl;
    gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
    gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
    this.texture(0, gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, bitmap.width, bitmap);
  }

  draw(name, width, height, uniforms) {
    const gl = this.gl, program = this.programs[name];
    gl.canvas.width = width;
    gl.canvas.height = height;
    gl.viewport(0, 0, width, height);
    gl.useProgram(program);
    for (const [key, [kind, value]] of Object.entries(uniforms)) {
      const at = gl.getUniformLocation(program, key);
      if (at === null) continue; // not used by this program
      if (kind === "i") gl.uniform1i(at, value);
      else if (kind === "f") gl.uniform1f(at, value);
      else if (kind === "2f") gl.uniform2f(at, value[0], value[1]);
      else if (kind === "3f") gl.uniform3f(at, value[0], value[1], value[2]);
    }
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  // RGBA bytes, rows from the top, base64 (what the test hook hands to a test)
  pixels() {
    const gl = this.gl, w = gl.canvas.width, h = gl.canvas.height;
    const raw = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, raw);
    const top = new Uint8Array(raw.length);
    for (let r = 0; r < h; r++) top.set(raw.subarray((h - 1 - r) * w * 4, (h - r) * w * 4), r * w * 4);
    let s = "";
    for (let i = 0; i < top.length; i += 0x8000) s += String.fromCharCode.apply(null, top.subarray(i, i + 0x8000));
    return { width: w, height: h, rgba: btoa(s) };
  }
}

// The frames of a view folder, fetched on demand and kept (float16 maps or decoded PNGs).
class Frames {
  constructor(manifest) {
    this.m = manifest;
    this.cache = new Map();
    this.bytes = manifest.kind === "svbrdf" ? manifest.size * manifest.size * manifest.channels_per_pixel * 2 : 0;
  }

  get(i) {
    if (!this.cache.has(i)) {
      const p = this.load(this.m.frames[i].file);
      this.cache.set(i, p);
      p.catch(() => this.cache.delete(i));
    }
    return this.cache.get(i);
  }

  async load(file) {
    const response = await fetchChecked(file, "frame");
    if (this.m.kind === "rgb") {
      const blob = await response.blob();
      let bitmap;
      try {
        bitmap = await createImageBitmap(blob, { colorSpaceConversion: "none", premultiplyAlpha: "none" });
      } catch (e) {
        throw new ViewError(`${file}: not a readable PNG (${e.message || e})`);
      }
      if (bitmap.width !== this.m.size || bitmap.height !== this.m.size)
        throw new ViewError(`${file}: ${bitmap.width}x${bitmap.height} pixels, view.json says ${this.m.size}x${this.m.size}`);
      return bitmap;
    }
    const buffer = await response.arrayBuffer();
    if (buffer.byteLength !== this.bytes)
      throw new ViewError(`${file}: truncated or damaged map file (${buffer.byteLength} bytes, expected ${this.bytes})`);
    return new Uint16Array(buffer);
  }

  async prefetch() {
    for (let i = 0; i < this.m.frames.length; i++) {
      try {
        await this.get(i);
      } catch (e) {
        showError(e.message);
        return;
      }
    }
  }
}

class Viewer {
  constructor(manifest) {
    this.m = manifest;
    this.frames = new Frames(manifest);
    this.state = { frame: 0, light: [0, 0], exposure: 0, map: "render", tiles: 1 };
    this.loadedFrame = -1;
    const svbrdf = manifest.kind === "svbrdf";
    this.flat = new Gpu($("flat"), svbrdf ? { flat: FLAT } : { image: IMAGE });
    this.sphere = svbrdf ? new Gpu($("sphere"), { sphere: SPHERE }) : null;
    for (const el of document.querySelectorAll(".svbrdf")) el.hidden = !svbrdf;
    $("sphere-view").hidden = !svbrdf;
    $("flat-hint").hidden = !svbrdf;
  }

  async show(i) {
    const data = await this.frames.get(i);
    if (this.loadedFrame !== i) {
      if (this.m.kind === "svbrdf") {
        this.flat.uploadMaps(this.m.size, data);
        this.sphere.uploadMaps(this.m.size, data);
      } else {
        this.flat.uploadImage(data);
      }
      this.loadedFrame = i;
    }
  }

  // set any of {frame, time, light, exposure, map, tiles} and draw; resolves when drawn
  async render(change = {}) {
    const s = this.state, m = this.m;
    if (change.time !== undefined) {
      let best = 0;
      m.frames.forEach((f, i) => {
        if (Math.abs(f.time - change.time) < Math.abs(m.frames[best].time - change.time)) best = i;
      });
      s.frame = best;
    }
    if (change.frame !== undefined) s.frame = Math.max(0, Math.min(m.frames.length - 1, change.frame | 0));
    if (change.light !== undefined) s.light = [Number(change.light[0]), Number(change.light[1])];
    if (change.exposure !== undefined) s.exposure = Number(change.exposure);
    if (change.map !== undefined) {
      if (!MAP_VIEWS.includes(change.map)) throw new ViewError(`unknown map view ${change.map}`);
      s.map = change.map;
    }
    if (change.tiles !== undefined) s.tiles = Math.max(1, Math.min(3, change.tiles | 0));
    await this.show(s.frame);
    const size = m.size, full = size * s.tiles;
    if (m.kind === "rgb") {
      this.flat.draw("image", full, full, { uImage: ["i", 0], uSize: ["i", size], uTiles: ["i", s.tiles] });
    } else {
      const frame = m.frames[s.frame];
      const common = {
        uA: ["i", 0],
        uB: ["i", 1],
        uC: ["i", 2],
        uSize: ["i", size],
        uIntensity: ["f", m.light_intensity],
        uExposure: ["f", s.exposure],
        uMap: ["i", MAP_VIEWS.indexOf(s.map)],
        uHeightRange: ["2f", frame.height_range],
        uLight: ["2f", s.light],
      };
      this.flat.draw("flat", full, full, {
        ...common,
        uWrap: ["i", s.tiles > 1 ? 1 : 0],
        uTiles: ["i", s.tiles],
        uHalfExtent: ["f", m.camera.half_extent],
        uLightZ: ["f", m.camera.light_z],
        uCamera: ["3f", m.camera.position],
      });
      const canvas = $("sphere").width;
      this.sphere.draw("sphere", canvas, canvas, {
        ...common,
        uWrap: ["i", 1],
        uCanvas: ["i", canvas],
        uCameraZ: ["f", SPHERE_CAMERA_Z],
        uTanHalf: ["f", SPHERE_TAN_HALF_FOV],
        uRepeat: ["f", SPHERE_REPEAT],
      });
    }
    this.syncControls();
  }

  syncControls() {
    const s = this.state, f = this.m.frames[s.frame];
    $("time").value = String(s.frame);
    $("time-label").textContent = `t = ${f.time.toFixed(3)} (frame ${s.frame + 1} of ${this.m.frames.length})`;
    $("exposure").value = String(s.exposure);
    $("exposure-label").textContent = `${s.exposure.toFixed(1)} EV`;
    $("map").value = s.map;
    $("tiles").value = String(s.tiles);
    $("light-label").textContent = `(${s.light[0].toFixed(2)}, ${s.light[1].toFixed(2)}) in the plane z = 1`;
    for (const b of document.querySelectorAll("#lights button")) {
      const xy = this.m.lights[b.dataset.light];
      b.classList.toggle("on", xy[0] === s.light[0] && xy[1] === s.light[1]);
    }
  }

  bindControls() {
    const draw = (change) => this.render(change).catch((e) => showError(e.message));
    $("time").max = String(this.m.frames.length - 1);
    $("time").addEventListener("input", (e) => draw({ frame: Number(e.target.value) }));
    $("exposure").addEventListener("input", (e) => draw({ exposure: Number(e.target.value) }));
    $("map").addEventListener("change", (e) => draw({ map: e.target.value }));
    $("tiles").addEventListener("change", (e) => draw({ tiles: Number(e.target.value) }));
    const lights = $("lights");
    for (const [name, xy] of Object.entries(this.m.lights || {})) {
      const b = document.createElement("button");
      b.type = "button";
      b.textContent = name;
      b.dataset.light = name;
      b.addEventListener("click", () => draw({ light: xy }));
      lights.insertBefore(b, $("light-label"));
    }
    const canvas = $("flat");
    const drag = (e) => {
      if (this.m.kind !== "svbrdf" || !(e.buttons & 1)) return;
      const r = canvas.getBoundingClientRect(), e0 = this.m.camera.half_extent;
      const x = ((e.clientX - r.left) / r.width) * 2 - 1, y = 1 - ((e.clientY - r.top) / r.height) * 2;
      draw({ light: [x * e0, y * e0] });
    };
    canvas.addEventListener("pointerdown", (e) => {
      canvas.setPointerCapture(e.pointerId);
      drag(e);
    });
    canvas.addEventListener("pointermove", drag);
    let playing = false, last = 0;
    const tick = (now) => {
      if (!playing) return;
      const fps = Math.max(1, Math.min(60, Number($("fps").value) || 20));
      if (now - last >= 1000 / fps) {
        last = now;
        draw({ frame: (this.state.frame + 1) % this.m.frames.length });
      }
      requestAnimationFrame(tick);
    };
    $("play").addEventListener("click", () => {
      playing = !playing;
      $("play").textContent = playing ? "pause" : "play";
      if (playing) requestAnimationFrame(tick);
    });
  }
}

export async function start() {
  let resolveReady, rejectReady;
  const ready = new Promise((res, rej) => ((resolveReady = res), (rejectReady = rej)));
  ready.catch(() => {}); // reported in the page; a test awaits it
  let viewer = null;
  // the test hook: set state and draw (resolves when drawn), read the pixels back
  window.ndaeView = {
    ready,
    render: async (change) => (await ready, await viewer.render(change), { ...viewer.state }),
    pixels: (which = "flat") => viewer[which].pixels(),
    state: () => (viewer ? { ...viewer.state, shown: viewer.loadedFrame } : null),
    manifest: () => viewer.m,
  };
  try {
    const m = checkManifest(await (await fetchChecked("view.json", "manifest")).json());
    $("title").textContent = `${m.title} · ${m.kind === "svbrdf" ? "svBRDF" : "RGB"} · ${m.size}x${m.size} · ${m.frames.length} frames`;
    viewer = new Viewer(m);
    viewer.bindControls();
    await viewer.render({ light: m.lights ? m.lights.centre : [0, 0] });
    viewer.frames.prefetch();
    resolveReady();
  } catch (e) {
    showError(e instanceof ViewError ? e.message : `ndae view: ${e.message || e}`);
    rejectReady(e);
  }
}
