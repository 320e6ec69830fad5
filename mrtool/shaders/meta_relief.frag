#version 300 es
// mrtool meta-relief runtime: fragment shader (WebGL2 / GLSL ES 3.00). See docs/runtime.md.
//
// Per fragment: the view ray is taken into the tangent frame (dP/ds, dP/dt, L n), intersected with
// the layer stack's depth field (Eq. 2 per sample: exact maximum-mipmap walk, or linear + binary
// search), shaded with the Eq. 1 normal, AO from B rescaled by Eq. 6 for the current depth scale,
// an optional albedo, and a self-shadow ray towards the light. The same contract as `mrtool preview`
// (mrtool/preview/relief.py, its kernels in mrtool/_native/relief.c), so both render the same picture.
//
// Conventions (docs/conventions.md): texture space s right, t up, texel (row, col) centred at
// ((col + 0.5) / W, 1 - (row + 0.5) / H), row 0 the image's top row; every map tiles (wraps).
// Depth d in [0, 1], 0 = the polygon (top), 1 = deepest, the point of depth d lies depth_scale * d
// texture units below the surface. Normals OpenGL (y follows +t), x and y stored, z recovered.
// AO is visibility in [0, 1] baked at the layer's recorded depth scale.
//
// Textures (all sampled with texelFetch: filtering is done here, exactly, so no sampler state or
// sRGB decoding applies; upload them as linear float data, sRGB OFF):
//   uDepthN  R32F atlas of layer N: entry 0 = the depth map (H x W); entries 1.. = its minimum-depth
//            pyramid (entry 1: H x W, each cell's shallowest corner; each next entry the minimum
//            of 2 x 2 nodes, sizes halved rounding up, down to 1 x 1). Rectangles in uDRect.
//   uShadeN  RGBA32F atlas of layer N: box-filtered pyramid (2 x 2 means, sizes halved rounding
//            up) of (normal x, normal y, AO, unused), normals DECODED (in [-1, 1]) and in OpenGL
//            convention. Rectangles in uSRect.
//   uColor   RGBA32F atlas: box-filtered pyramid of the albedo in LINEAR light (decode sRGB first).
// An atlas rectangle is ivec4(x, y, w, h) in texels; entry e of layer N is uDRect[N * 16 + e].

precision highp float;
precision highp int;
precision highp sampler2D;

#define MAX_LAYERS 4
#define MAX_LEVELS 16
// Safety cap on traversal steps per ray (a grazing ray crosses at most a few thousand cells).
#define MAX_ITER 4096
// Cell location bias (texels): a point on a cell boundary is taken in the cell the ray enters.
// Float32 rounding of X = X0 + kx d is about 6e-8 |X|, so the bias grows with |X|.
#define CELL_BIAS_ABS 1e-4
#define CELL_BIAS_REL 1e-6

in vec3 vPos;
in vec2 vUV;
in vec3 vT;
in vec3 vB;
in vec3 vN;
out vec4 fragColor;

uniform sampler2D uDepth0;
uniform sampler2D uDepth1;
uniform sampler2D uDepth2;
uniform sampler2D uDepth3;
uniform sampler2D uShade0;
uniform sampler2D uShade1;
uniform sampler2D uShade2;
uniform sampler2D uShade3;
uniform sampler2D uColor;

uniform ivec4 uDRect[MAX_LAYERS * MAX_LEVELS];
uniform int uDCount[MAX_LAYERS];   // entries in layer N's depth atlas (1 + pyramid levels)
uniform ivec4 uSRect[MAX_LAYERS * MAX_LEVELS];
uniform int uSCount[MAX_LAYERS];   // levels in layer N's shade atlas
uniform ivec4 uCRect[MAX_LEVELS];
uniform int uCCount;

// The depth stack: uNumD layers (uDLayer[j] = texture index), Eq. 2 weights uDWt (sum 1: combine's
// rule, u_i S_i / S with u_i = wd_i / max wd), tile factors relative to the base, and the stack's
// shallowest possible depth uDLow = sum_j uDWt[j] min(d_j).
uniform int uNumD;
uniform int uDLayer[MAX_LAYERS];
uniform float uDWt[MAX_LAYERS];
uniform float uDTile[MAX_LAYERS];
uniform float uDLow;
// The shading stack: uNumS layers, Eq. 1 weights uSWn (sum 1 over the layers with normals),
// uSAO[j] = 1 when the layer's AO counts (AO on, the layer has AO and wd > 0).
uniform int uNumS;
uniform int uSLayer[MAX_LAYERS];
uniform float uSWn[MAX_LAYERS];
uniform float uSTile[MAX_LAYERS];
uniform float uSAO[MAX_LAYERS];

uniform vec3 uEye;            // camera position, world
uniform vec3 uLight;          // unit direction towards the (directional) light, world
uniform float uDepthScale;    // depth of d = 1 in texture units (the stack's own S, or a new one)
uniform float uK;             // uDepthScale / S: normal slopes scale by it, AO follows by Eq. 6
uniform float uTile;          // texture repeats per unit of the mesh's texture coordinates
uniform int uSearch;          // 0 = exact (maximum-mipmap walk), 1 = linear + binary search
uniform int uSteps;           // linear search steps
uniform int uRefine;          // binary refinement steps
uniform bool uShadows;
uniform bool uAO;
uniform float uAmbient;       // shading constants (mrtool/preview/shading.py)
uniform float uDiffuse;
uniform float uSpecular;
uniform float uShininess;
uniform float uShadowBias;    // in units of the full relief depth
uniform float uMinCos;        // grazing limit of the view ray against the polygon
uniform int uCost;            // 1: output the fragment's texel fetch count instead of colour
                              // (R = count mod 256, G = count / 256, B = 0; docs/runtime.md)

int gFetches = 0;             // texel fetches of this fragment (for uCost)

// ---------------------------------------------------------------------------------------------
// texel fetches (a sampler array cannot be indexed by a variable in GLSL ES 3.00)

float dTexel(int layer, int entry, int col, int row) {
    ivec4 r = uDRect[layer * MAX_LEVELS + entry];
    ivec2 p = r.xy + ivec2(col, row);
    gFetches++;
    if (layer == 0) return texelFetch(uDepth0, p, 0).r;
    if (layer == 1) return texelFetch(uDepth1, p, 0).r;
    if (layer == 2) return texelFetch(uDepth2, p, 0).r;
    return texelFetch(uDepth3, p, 0).r;
}

vec3 sTexel(int layer, int level, int col, int row) {
    ivec4 r = uSRect[layer * MAX_LEVELS + level];
    ivec2 p = r.xy + ivec2(col, row);
    gFetches++;
    if (layer == 0) return texelFetch(uShade0, p, 0).rgb;
    if (layer == 1) return texelFetch(uShade1, p, 0).rgb;
    if (layer == 2) return texelFetch(uShade2, p, 0).rgb;
    return texelFetch(uShade3, p, 0).rgb;
}

int wrapi(float f, int n) {
    float fn = float(n);
    int i = int(f - fn * floor(f / fn));
    return clamp(i, 0, n - 1);
}

float cellBias(float x, float k) {
    float b = CELL_BIAS_ABS + abs(x) * CELL_BIAS_REL;
    return k > 0.0 ? b : (k < 0.0 ? -b : 0.0);
}

// ---------------------------------------------------------------------------------------------
// the depth field: bilinear between texel centres, toroidal. In layer cell coordinates
// X = s W - 1/2, Y = (1 - t) H - 1/2 a ray is X(d) = X0 + kx d, Y(d) = Y0 + ky d.

// Bilinear depth along the ray inside the cell holding (X, Y): A0 + A1 tau + A2 tau^2 (tau = depth
// travelled from d); returns the depth at which the ray leaves the cell.
float cellQuadratic(int layer, float X, float Y, float kx, float ky, float d,
                    out float A0, out float A1, out float A2) {
    ivec4 r = uDRect[layer * MAX_LEVELS];
    int w = r.z;
    int h = r.w;
    float fx = floor(X + cellBias(X, kx));
    float fy = floor(Y + cellBias(Y, ky));
    float u0 = X - fx;
    float v0 = Y - fy;
    int c0 = wrapi(fx, w);
    int r0 = wrapi(fy, h);
    int c1 = c0 + 1 == w ? 0 : c0 + 1;
    int r1 = r0 + 1 == h ? 0 : r0 + 1;
    float d00 = dTexel(layer, 0, c0, r0);
    float d10 = dTexel(layer, 0, c1, r0);
    float d01 = dTexel(layer, 0, c0, r1);
    float d11 = dTexel(layer, 0, c1, r1);
    float b = d10 - d00;
    float c = d01 - d00;
    float e = d00 - d10 - d01 + d11;
    A0 = d00 + b * u0 + c * v0 + e * u0 * v0;
    A1 = b * kx + c * ky + e * (u0 * ky + v0 * kx);
    A2 = e * kx * ky;
    float tx = kx > 0.0 ? (1.0 - u0) / kx : (kx < 0.0 ? -u0 / kx : 1e30);
    float ty = ky > 0.0 ? (1.0 - v0) / ky : (ky < 0.0 ? -v0 / ky : 1e30);
    return d + min(tx, ty);
}

// Smallest tau in [0, tauMax] with F0 + F1 tau + F2 tau^2 >= 0, or -1.
float firstRoot(float F0, float F1, float F2, float tauMax) {
    if (F0 >= 0.0) return 0.0;
    float lim = tauMax * (1.0 + 1e-6) + 1e-7;
    float best = -1.0;
    if (abs(F2) < 1e-12) {
        if (F1 > 0.0) {
            float t = -F0 / F1;
            if (t <= lim) best = t;
        }
    } else {
        float disc = F1 * F1 - 4.0 * F2 * F0;
        if (disc >= 0.0) {
            float sq = sqrt(disc);
            float q = -0.5 * (F1 + (F1 >= 0.0 ? sq : -sq));
            best = 1e30;
            if (q != 0.0) {
                float t1 = q / F2;
                float t2 = F0 / q;
                if (t1 >= 0.0 && t1 <= lim && t1 < best) best = t1;
                if (t2 >= 0.0 && t2 <= lim && t2 < best) best = t2;
            }
            if (best == 1e30) best = -1.0;
        }
    }
    return min(best, tauMax);
}

// Shallowest depth of the pyramid node at `level` holding (X, Y); exitD: where the ray leaves it.
float nodeMin(int layer, int level, float X, float Y, float kx, float ky, float d, out float exitD) {
    ivec4 r0 = uDRect[layer * MAX_LEVELS];
    int w = r0.z;
    int h = r0.w;
    float fx = floor(X + cellBias(X, kx));
    float fy = floor(Y + cellBias(Y, ky));
    int cx = wrapi(fx, w);
    int cy = wrapi(fy, h);
    int nx = cx >> level;
    int ny = cy >> level;
    float size = float(1 << level);
    float xlo = fx - float(cx) + float(nx) * size;
    float xhi = min(xlo + size, fx - float(cx) + float(w));
    float ylo = fy - float(cy) + float(ny) * size;
    float yhi = min(ylo + size, fy - float(cy) + float(h));
    float tx = kx > 0.0 ? (xhi - X) / kx : (kx < 0.0 ? (xlo - X) / kx : 1e30);
    float ty = ky > 0.0 ? (yhi - Y) / ky : (ky < 0.0 ? (ylo - Y) / ky : 1e30);
    exitD = d + min(tx, ty);
    return dTexel(layer, 1 + level, nx, ny);
}

// Exact first crossing with one layer: maximum-mipmap traversal (Tevs, Ihrke and Seidel 2008,
// minimum depth), the bilinear patch solved in closed form inside a level-0 cell.
float traceMip(int layer, float X0, float Y0, float kx, float ky) {
    int top = uDCount[layer] - 2;  // pyramid levels 0..top
    float d = 0.0;
    float gmin = dTexel(layer, 1 + top, 0, 0);
    if (gmin > d) d = gmin;
    int level = top > 0 ? top - 1 : 0;
    for (int it = 0; it < MAX_ITER; it++) {
        if (d >= 1.0) return 1.0;
        float X = X0 + kx * d;
        float Y = Y0 + ky * d;
        if (level == 0) {
            float A0, A1, A2;
            float de = cellQuadratic(layer, X, Y, kx, ky, d, A0, A1, A2);
            float end = min(de, 1.0);
            float tau = firstRoot(d - A0, 1.0 - A1, -A2, end - d);
            if (tau >= 0.0) return d + tau;
            d = de;
            if (top > 0) level = 1;
            continue;
        }
        float dexit;
        float m = nodeMin(layer, level, X, Y, kx, ky, d, dexit);
        if (d < m) {
            if (m < dexit) {
                d = m;
                level -= 1;
            } else {
                d = dexit;
                if (level < top - 1) level += 1;
            }
        } else {
            level -= 1;
        }
    }
    return d;
}

// Exact first crossing in [dStart, dEnd) with the Eq. 2 sum of the stack, walking every layer's
// cell boundaries (between two, the sum is a quadratic); -1 if none, 1 at the deepest depth.
float traceStackRange(float X0[MAX_LAYERS], float Y0[MAX_LAYERS], float kx[MAX_LAYERS],
                      float ky[MAX_LAYERS], float dStart, float dEnd) {
    float d = dStart;
    for (int it = 0; it < MAX_ITER; it++) {
        if (d >= 1.0) return 1.0;
        if (d >= dEnd) return -1.0;
        float F0 = d;
        float F1 = 1.0;
        float F2 = 0.0;
        float seg = min(dEnd, 1.0);
        for (int j = 0; j < MAX_LAYERS; j++) {
            if (j >= uNumD) break;
            float A0, A1, A2;
            float de = cellQuadratic(uDLayer[j], X0[j] + kx[j] * d, Y0[j] + ky[j] * d, kx[j], ky[j],
                                     d, A0, A1, A2);
            F0 -= uDWt[j] * A0;
            F1 -= uDWt[j] * A1;
            F2 -= uDWt[j] * A2;
            seg = min(seg, de);
        }
        float tau = firstRoot(F0, F1, F2, seg - d);
        if (tau >= 0.0) return d + tau;
        d = seg;
    }
    return d;
}

// Exact first crossing with a stack: regions where the ray stays above the sum of each layer's
// shallowest point in its 8 x 8-cell pyramid node are stepped over whole (preview's
// STACK_LEVEL_CELLS), the rest walked cell by cell.
float traceStack(float X0[MAX_LAYERS], float Y0[MAX_LAYERS], float kx[MAX_LAYERS],
                 float ky[MAX_LAYERS], float dStart) {
    float d = dStart;
    for (int it = 0; it < MAX_ITER; it++) {
        if (d >= 1.0) return 1.0;
        float bound = 0.0;
        float end = 2.0;
        for (int j = 0; j < MAX_LAYERS; j++) {
            if (j >= uNumD) break;
            int L = uDLayer[j];
            int level = min(3, uDCount[L] - 2);
            float e;
            float m = nodeMin(L, level, X0[j] + kx[j] * d, Y0[j] + ky[j] * d, kx[j], ky[j], d, e);
            bound += uDWt[j] * m;
            end = min(end, e);
        }
        if (d < bound) {
            d = bound < end ? bound : end;
            continue;
        }
        float r = traceStackRange(X0, Y0, kx, ky, d, end);
        if (r >= 0.0) return r;
        d = end;
    }
    return d;
}

// Eq. 2 depth of the stack under the ray at depth parameter d (bilinear per layer).
float depthAt(float X0[MAX_LAYERS], float Y0[MAX_LAYERS], float kx[MAX_LAYERS],
              float ky[MAX_LAYERS], float d) {
    float tot = 0.0;
    for (int j = 0; j < MAX_LAYERS; j++) {
        if (j >= uNumD) break;
        int L = uDLayer[j];
        ivec4 r = uDRect[L * MAX_LEVELS];
        float X = X0[j] + kx[j] * d;
        float Y = Y0[j] + ky[j] * d;
        float fx = floor(X);
        float fy = floor(Y);
        float u = X - fx;
        float v = Y - fy;
        int c0 = wrapi(fx, r.z);
        int r0 = wrapi(fy, r.w);
        int c1 = c0 + 1 == r.z ? 0 : c0 + 1;
        int r1 = r0 + 1 == r.w ? 0 : r0 + 1;
        float val = (1.0 - u) * (1.0 - v) * dTexel(L, 0, c0, r0) + u * (1.0 - v) * dTexel(L, 0, c1, r0)
                  + (1.0 - u) * v * dTexel(L, 0, c0, r1) + u * v * dTexel(L, 0, c1, r1);
        tot += uDWt[j] * val;
    }
    return tot;
}

// The paper's search (Policarpo, Oliveira and Comba 2005): uSteps equal depth steps from the
// polygon to d = 1, then uRefine bisections.
float traceLinear(float X0[MAX_LAYERS], float Y0[MAX_LAYERS], float kx[MAX_LAYERS],
                  float ky[MAX_LAYERS]) {
    float lo = 0.0;
    float hi = 1.0;
    for (int i = 1; i <= 4096; i++) {
        if (i > uSteps) break;
        float di = float(i) / float(uSteps);
        if (di >= depthAt(X0, Y0, kx, ky, di)) {
            hi = di;
            break;
        }
        lo = di;
    }
    for (int i = 0; i < 64; i++) {
        if (i >= uRefine) break;
        float mid = 0.5 * (lo + hi);
        if (mid >= depthAt(X0, Y0, kx, ky, mid)) hi = mid; else lo = mid;
    }
    return hi;
}

// Per-layer cell coordinates of the ray s(d) = s0 + sd d, t(d) = t0 + td d. The origin is brought
// into the first tile (everything wraps) to keep float32 precision.
void rayCoeffs(float s0, float t0, float sd, float td, out float X0[MAX_LAYERS],
               out float Y0[MAX_LAYERS], out float kx[MAX_LAYERS], out float ky[MAX_LAYERS]) {
    for (int j = 0; j < MAX_LAYERS; j++) {
        X0[j] = 0.0; Y0[j] = 0.0; kx[j] = 0.0; ky[j] = 0.0;
        if (j >= uNumD) continue;
        ivec4 r = uDRect[uDLayer[j] * MAX_LEVELS];
        float sc = uDTile[j];
        float ss = s0 * sc;
        float tt = t0 * sc;
        ss -= floor(ss);
        tt -= floor(tt);
        X0[j] = ss * float(r.z) - 0.5;
        Y0[j] = (1.0 - tt) * float(r.w) - 0.5;
        kx[j] = sd * sc * float(r.z);
        ky[j] = -td * sc * float(r.w);
    }
}

float trace(float s0, float t0, float sd, float td) {
    float X0[MAX_LAYERS], Y0[MAX_LAYERS], kx[MAX_LAYERS], ky[MAX_LAYERS];
    rayCoeffs(s0, t0, sd, td, X0, Y0, kx, ky);
    if (uSearch == 1) return traceLinear(X0, Y0, kx, ky);
    if (uNumD == 1) return traceMip(uDLayer[0], X0[0], Y0[0], kx[0], ky[0]);
    return traceStack(X0, Y0, kx, ky, uDLow);
}

// ---------------------------------------------------------------------------------------------
// filtered lookups: bilinear (wrapped) per level, trilinear between levels

vec3 sBilinear(int layer, int level, float s, float t) {
    ivec4 r = uSRect[layer * MAX_LEVELS + level];
    float x = s * float(r.z) - 0.5;
    float y = (1.0 - t) * float(r.w) - 0.5;
    float fx = floor(x);
    float fy = floor(y);
    float u = x - fx;
    float v = y - fy;
    int c0 = wrapi(fx, r.z);
    int r0 = wrapi(fy, r.w);
    int c1 = c0 + 1 == r.z ? 0 : c0 + 1;
    int r1 = r0 + 1 == r.w ? 0 : r0 + 1;
    return (1.0 - u) * (1.0 - v) * sTexel(layer, level, c0, r0) + u * (1.0 - v) * sTexel(layer, level, c1, r0)
         + (1.0 - u) * v * sTexel(layer, level, c0, r1) + u * v * sTexel(layer, level, c1, r1);
}

vec3 sTrilinear(int layer, float s, float t, float lod) {
    int n = uSCount[layer];
    if (!(lod > 0.0)) return sBilinear(layer, 0, s, t);
    if (lod >= float(n - 1)) return sBilinear(layer, n - 1, s, t);
    int k = int(lod);
    float f = lod - float(k);
    return (1.0 - f) * sBilinear(layer, k, s, t) + f * sBilinear(layer, k + 1, s, t);
}

vec3 cBilinear(int level, float s, float t) {
    ivec4 r = uCRect[level];
    gFetches += 4;
    float x = s * float(r.z) - 0.5;
    float y = (1.0 - t) * float(r.w) - 0.5;
    float fx = floor(x);
    float fy = floor(y);
    float u = x - fx;
    float v = y - fy;
    int c0 = wrapi(fx, r.z);
    int r0 = wrapi(fy, r.w);
    int c1 = c0 + 1 == r.z ? 0 : c0 + 1;
    int r1 = r0 + 1 == r.w ? 0 : r0 + 1;
    return (1.0 - u) * (1.0 - v) * texelFetch(uColor, r.xy + ivec2(c0, r0), 0).rgb
         + u * (1.0 - v) * texelFetch(uColor, r.xy + ivec2(c1, r0), 0).rgb
         + (1.0 - u) * v * texelFetch(uColor, r.xy + ivec2(c0, r1), 0).rgb
         + u * v * texelFetch(uColor, r.xy + ivec2(c1, r1), 0).rgb;
}

vec3 cTrilinear(float s, float t, float lod) {
    int n = uCCount;
    if (!(lod > 0.0)) return cBilinear(0, s, t);
    if (lod >= float(n - 1)) return cBilinear(n - 1, s, t);
    int k = int(lod);
    float f = lod - float(k);
    return (1.0 - f) * cBilinear(k, s, t) + f * cBilinear(k + 1, s, t);
}

// Solve a T + b B + c N = v (Cramer's rule); false when singular.
bool solve3(vec3 T, vec3 B, vec3 N, vec3 v, out vec3 x) {
    float det = dot(T, cross(B, N));
    if (abs(det) < 1e-30) { x = vec3(0.0); return false; }
    x = vec3(dot(v, cross(B, N)), dot(T, cross(v, N)), dot(T, cross(B, v))) / det;
    return true;
}

// The paper's Eq. 6: AO after the depth is scaled by k.
float rescaleAO(float ao, float k) {
    return ao / (k * k * (1.0 - ao) + ao);
}

vec3 linearToSrgb(vec3 c) {
    c = clamp(c, 0.0, 1.0);
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}

void main() {
    vec2 uv = vUV * uTile;
    // texture footprint of the pixel (derivatives before any non-uniform branch)
    vec2 dx = dFdx(uv);
    vec2 dy = dFdy(uv);
    float rho = sqrt(max(dot(dx, dx), dot(dy, dy)));

    vec3 D = normalize(vPos - uEye);
    vec3 T = vT / uTile;
    vec3 B = vB / uTile;
    vec3 N = normalize(vN);
    if (dot(D, N) > 0.0) N = -N;  // a back face: the relief lies behind it, seen from this side
    // the relief's unit of depth is one texture unit: sqrt(|T x B|)
    float Lsc = sqrt(length(cross(T, B)));
    vec3 NL = N * Lsc;
    vec3 sol;
    if (!solve3(T, B, NL, D, sol)) discard;
    float dn = sol.z;
    float lim = -uMinCos * length(sol);
    if (dn > lim) dn = lim;  // grazing ray: clamp its slope
    float sd = -sol.x * uDepthScale / dn;
    float td = -sol.y * uDepthScale / dn;
    float s0 = uv.x;
    float t0 = uv.y;
    float dhit = trace(s0, t0, sd, td);
    float sh = s0 + sd * dhit;
    float th = t0 + td * dhit;

    // normal (Eq. 1) and AO (Eq. 6 per layer, multiplied) at the hit
    vec3 nts = vec3(0.0);
    float ao = 1.0;
    for (int j = 0; j < MAX_LAYERS; j++) {
        if (j >= uNumS) break;
        int L = uSLayer[j];
        float sc = uSTile[j];
        ivec4 r = uSRect[L * MAX_LEVELS];
        float lod = log2(max(rho * sc * float(max(r.z, r.w)), 1e-12));
        vec3 smp = sTrilinear(L, sh * sc, th * sc, lod);
        float nx = smp.x * uK;
        float ny = smp.y * uK;
        float nz = sqrt(max(0.0, 1.0 - smp.x * smp.x - smp.y * smp.y));
        float ln = sqrt(nx * nx + ny * ny + nz * nz);
        if (ln > 0.0) nts += (uSWn[j] / ln) * vec3(nx, ny, nz);
        if (uAO && uSAO[j] > 0.0) ao *= rescaleAO(smp.z, uK);
    }
    // orthonormal shading frame (Gram-Schmidt), bitangent on B's side
    vec3 n = N;
    vec3 t = T - dot(T, n) * n;
    float tl = length(t);
    if (tl > 0.0) t /= tl;
    vec3 b = cross(n, t);
    if (dot(b, B) < 0.0) b = -b;
    vec3 wnrm = nts.x * t + nts.y * b + nts.z * n;
    float wl = length(wnrm);
    wnrm = wl > 0.0 ? wnrm / wl : n;

    float ndl = dot(wnrm, uLight);
    float vis = 0.0;
    if (ndl > 0.0) {
        vis = 1.0;
        vec3 lsol;
        if (uShadows && solve3(T, B, NL, uLight, lsol)) {
            if (lsol.z <= 0.0) {
                vis = 0.0;  // the light is below the polygon
            } else if (dhit > uShadowBias) {
                // from where the light ray enters the relief (d = 0) back to the hit
                float sl = -lsol.x * uDepthScale / lsol.z;
                float tl2 = -lsol.y * uDepthScale / lsol.z;
                float dl = trace(sh - sl * dhit, th - tl2 * dhit, sl, tl2);
                if (dl < dhit - uShadowBias) vis = 0.0;
            }
        }
    }
    float spec = 0.0;
    if (vis > 0.0) {
        vec3 hv = uLight - D;
        float hl = length(hv);
        if (hl > 0.0) {
            float ndh = dot(wnrm, hv) / hl;
            if (ndh > 0.0) spec = uSpecular * pow(ndh, uShininess);
        }
    }
    ivec4 cr = uCRect[0];
    float lodc = log2(max(rho * float(max(cr.z, cr.w)), 1e-12));
    vec3 albedo = cTrilinear(sh, th, lodc);
    float lit = uAmbient * ao + uDiffuse * ndl * vis;
    fragColor = vec4(linearToSrgb(albedo * lit + spec), 1.0);
    if (uCost == 1) {
        fragColor = vec4(float(gFetches % 256) / 255.0, float(min(gFetches / 256, 255)) / 255.0, 0.0, 1.0);
    }
}
