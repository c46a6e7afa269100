/* preview.cl — render kernels of `envbake preview` (host side: envbake/preview.py).
 *
 * preview_split_sum / preview_reference render one strip of spheres (one per column, unit radius,
 * seen by a pinhole camera) lit by the baked IBL set or by Monte Carlo over the source HDRI.
 * preview_sdf sphere-traces a baked distance volume standing on a ground plane, with soft shadows.
 * Every output pixel is float4: rgb radiance, and in .w what the host measures (n.v on a sphere,
 * visibility on the ground, -1 elsewhere).
 */
#include "common.h"
#include "microfacet.h"


/* -- camera of one sphere cell -------------------------------------------------------------- */

/* Ray through pixel (x, y) of a strip `width` x `height` cut into `columns` cells; the camera of
 * every cell sits at distance `dist` on +Z (turned by yaw c, s about +Y) looking at the origin. */
inline int cell_ray(int x, int y, int width, int height, int columns, float tan_half, float dist,
                    float c, float s, float3 *origin, float3 *dir)
{
    float cell_w = (float)width / (float)columns;
    int col = min((int)((float)x / cell_w), columns - 1);
    float half_px = 0.5f * fmin(cell_w, (float)height);
    float px = ((float)x + 0.5f - ((float)col + 0.5f) * cell_w) / half_px;
    float py = -((float)y + 0.5f - 0.5f * (float)height) / half_px;
    float3 d = normalize((float3)(px * tan_half, py * tan_half, -1.0f));
    *dir = rotate_y(d, c, s);
    *origin = rotate_y((float3)(0.0f, 0.0f, dist), c, s);
    return col;
}

/* Distance along the ray to the unit sphere at the origin, or -1. */
inline float hit_sphere(float3 o, float3 d)
{
    float b = dot(o, d);
    float disc = b * b - (dot(o, o) - 1.0f);
    if (disc < 0.0f) return -1.0f;
    return -b - sqrt(disc);
}

/* -- microfacet BRDF: GGX or Beckmann, height-correlated Smith, Schlick Fresnel --------------- */

inline float smith_lambda(int ndf, float alpha, float cos_t)
{
    float c2 = cos_t * cos_t;
    float tan2 = fmax(1.0f - c2, 0.0f) / c2;
    if (ndf == NDF_GGX)
        return 0.5f * (-1.0f + sqrt(1.0f + alpha * alpha * tan2));
    if (tan2 <= 0.0f) return 0.0f;
    float a = 1.0f / (alpha * sqrt(tan2));
    return 0.5f * (exp(-a * a) / (a * 1.7724538509f) - erfc(a));
}

/* Specular D G2 / (4 n.v n.l), the microfacet BRDF before Fresnel; *fc = (1 - v.h)^5. */
inline float spec_term(int ndf, float alpha, float nv, float nl, float nh, float vh, float *fc)
{
    float lv = smith_lambda(ndf, alpha, nv), ll = smith_lambda(ndf, alpha, nl);
    float g2 = 1.0f / (1.0f + lv + ll);
    float m = 1.0f - vh;
    float m2 = m * m;
    *fc = m2 * m2 * m;  /* Schlick: F = f0 + (1 - f0) fc */
    return ndf_eval(ndf, alpha * alpha, nh) * g2 / (4.0f * nv * nl);
}

/* -- split sum -------------------------------------------------------------------------------- */

inline float2 lut_bilinear(__global const float2 *lut, int n, float nv, float r)
{
    float x = clamp(nv * (float)n - 0.5f, 0.0f, (float)(n - 1));
    float y = clamp(r * (float)n - 0.5f, 0.0f, (float)(n - 1));
    int x0 = min((int)x, n - 1), y0 = min((int)y, n - 1);
    int x1 = min(x0 + 1, n - 1), y1 = min(y0 + 1, n - 1);
    float fx = x - (float)x0, fy = y - (float)y0;
    float2 top = mix(lut[y0 * n + x0], lut[y0 * n + x1], fx);
    float2 bottom = mix(lut[y1 * n + x0], lut[y1 * n + x1], fx);
    return mix(top, bottom, fy);
}

/* Strip of spheres shaded by the split sum: the specular cube levels (concatenated, level k of face
 * n0 >> k at offset[k] float4s) read at lod = r (L - 1) with trilinear filtering, times
 * f0 A + B from the LUT, plus albedo x irradiance (E/pi). Background: specular level 0. */
__kernel void preview_split_sum(int width, int height, int columns, __global const float *roughness,
                                __global const float4 *specular, __global const int *offset, int levels, int n0,
                                __global const float4 *irradiance, int irr_n,
                                __global const float2 *lut, int lut_n,
                                float f0, float albedo, int dominant, float tan_half, float dist, float yaw_c, float yaw_s,
                                __global float4 *out)
{
    int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float3 o, d;
    int col = cell_ray(x, y, width, height, columns, tan_half, dist, yaw_c, yaw_s, &o, &d);
    float t = hit_sphere(o, d);
    if (t < 0.0f) {
        float4 sky = sample_cube(specular, n0, d);
        out[y * width + x] = (float4)(sky.xyz, -1.0f);
        return;
    }
    float3 n = normalize(o + t * d), v = -d;
    float nv = fmax(dot(n, v), 1e-4f);
    float3 refl = 2.0f * dot(n, v) * n - v;
    float r = roughness[col];
    if (dominant) {  /* the lobe's peak leans from the mirror direction to n as it widens */
        float alpha = r * r, smooth = 1.0f - alpha;
        refl = normalize(mix(n, refl, smooth * (sqrt(smooth) + alpha)));
    }
    float lod = r * (float)(levels - 1);
    int l0 = min((int)lod, levels - 1), l1 = min(l0 + 1, levels - 1);
    float4 s0 = sample_cube(specular + offset[l0], n0 >> l0, refl);
    float4 s1 = sample_cube(specular + offset[l1], n0 >> l1, refl);
    float3 pre = mix(s0, s1, lod - (float)l0).xyz;
    float2 ab = lut_bilinear(lut, lut_n, nv, r);
    float3 color = pre * (f0 * ab.x + ab.y);
    if (albedo > 0.0f)
        color += albedo * sample_cube(irradiance, irr_n, n).xyz;
    out[y * width + x] = (float4)(color, nv);
}

/* -- Monte Carlo reference -------------------------------------------------------------------- */

inline uint hash_u32(uint x)
{
    x ^= x >> 16; x *= 0x7feb352dU; x ^= x >> 15; x *= 0x846ca68bU; x ^= x >> 16;
    return x;
}

inline float radical_inverse(uint bits)
{
    bits = (bits << 16) | (bits >> 16);
    bits = ((bits & 0x55555555U) << 1) | ((bits & 0xAAAAAAAAU) >> 1);
    bits = ((bits & 0x33333333U) << 2) | ((bits & 0xCCCCCCCCU) >> 2);
    bits = ((bits & 0x0F0F0F0FU) << 4) | ((bits & 0xF0F0F0F0U) >> 4);
    bits = ((bits & 0x00FF00FFU) << 8) | ((bits & 0xFF00FF00U) >> 8);
    return (float)(bits >> 8) * (1.0f / 16777216.0f);
}

/* Sample i of an n-point Hammersley set, shifted by (su, sv) mod 1 (Cranley–Patterson). */
inline float2 hammersley(uint i, uint n, float su, float sv)
{
    float u = ((float)i + 0.5f) / (float)n + su, v = radical_inverse(i) + sv;
    return (float2)(u - floor(u), v - floor(v));
}

/* First index k in [0, n) with cdf[k + 1] > u (cdf has n + 1 entries, cdf[0] = 0, cdf[n] = 1). */
inline int cdf_search(__global const float *cdf, int n, float u)
{
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (cdf[mid + 1] > u) hi = mid; else lo = mid + 1;
    }
    return lo;
}

inline void frame(float3 n, float3 *t, float3 *b)
{
    float3 a = fabs(n.y) < 0.999f ? (float3)(0.0f, 1.0f, 0.0f) : (float3)(1.0f, 0.0f, 0.0f);
    *t = normalize(cross(a, n));
    *b = cross(n, *t);
}

/* GGX visible-normal sample (Heitz 2018) in the local frame where n = +z. */
inline float3 sample_ggx_vndf(float3 v, float alpha, float2 u)
{
    float3 vh = normalize((float3)(alpha * v.x, alpha * v.y, v.z));
    float len2 = vh.x * vh.x + vh.y * vh.y;
    float3 t1 = len2 > 0.0f ? (float3)(-vh.y, vh.x, 0.0f) * rsqrt(len2) : (float3)(1.0f, 0.0f, 0.0f);
    float3 t2 = cross(vh, t1);
    float r = sqrt(u.x), phi = 2.0f * PI_F * u.y;
    float p1 = r * cos(phi), p2 = r * sin(phi);
    float s = 0.5f * (1.0f + vh.z);
    p2 = (1.0f - s) * sqrt(fmax(1.0f - p1 * p1, 0.0f)) + s * p2;
    float3 nh = p1 * t1 + p2 * t2 + sqrt(fmax(0.0f, 1.0f - p1 * p1 - p2 * p2)) * vh;
    return normalize((float3)(alpha * nh.x, alpha * nh.y, fmax(nh.z, 0.0f)));
}

/* Beckmann NDF sample (D(h) n.h) in the local frame. */
inline float3 sample_beckmann(float alpha, float2 u)
{
    float tan2 = -alpha * alpha * log(fmax(1.0f - u.x, 1e-12f));
    float ct = rsqrt(1.0f + tan2), st = sqrt(fmax(1.0f - ct * ct, 0.0f));
    float phi = 2.0f * PI_F * u.y;
    return (float3)(st * cos(phi), st * sin(phi), ct);
}

/* Solid-angle pdf of the specular strategy for half vector h (world), given nv, nh, vh. */
inline float spec_pdf(int ndf, float alpha, float nv, float nh, float vh)
{
    float d = ndf_eval(ndf, alpha * alpha, nh);
    if (ndf == NDF_GGX) {
        float g1 = 1.0f / (1.0f + smith_lambda(ndf, alpha, nv));
        return g1 * d / (4.0f * nv);  /* VNDF: G1 v.h D / n.v, times the 1 / (4 v.h) Jacobian */
    }
    return d * nh / (4.0f * vh);
}

/* Strip of spheres lit by the source equirect (rotated like the bake: source dir = R(-rot) l), by
 * the multi-sample balance heuristic over three strategies: the NDF (GGX visible normals or
 * Beckmann normals), the cosine lobe (diffuse only) and the environment (pixels with probability
 * env_weight, uniform in (u, v) inside the pixel; env_pdf holds weight * w h / (2 pi^2), so the
 * solid-angle pdf is env_pdf / sin(theta)). The sample sets are Hammersley, shifted per pixel. */
__kernel void preview_reference(int width, int height, int columns, __global const float *roughness,
                                __global const float4 *env, int ew, int eh,
                                __global const float *row_cdf, __global const float *col_cdf,
                                __global const float *env_pdf, float rot_c, float rot_s,
                                int ndf, float f0, float albedo, int n_spec, int n_diff, int n_env,
                                float tan_half, float dist, float yaw_c, float yaw_s,
                                __global float4 *out)
{
    int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float3 o, d;
    int col = cell_ray(x, y, width, height, columns, tan_half, dist, yaw_c, yaw_s, &o, &d);
    float t = hit_sphere(o, d);
    if (t < 0.0f) {
        float2 uv = dir_to_equirect(rotate_y(d, rot_c, -rot_s));
        out[y * width + x] = (float4)(sample_equirect(env, ew, eh, uv.x, uv.y).xyz, -1.0f);
        return;
    }
    float3 n = normalize(o + t * d), v = -d;
    float nv = fmax(dot(n, v), 1e-4f);
    float3 tx, ty;
    frame(n, &tx, &ty);
    float3 v_local = (float3)(dot(v, tx), dot(v, ty), nv);
    float r = roughness[col];
    float alpha = fmax(r * r, 1e-3f);
    uint seed = hash_u32((uint)(y * width + x) * 3u + 0x9e3779b9u);
    float shift[6];
    for (int k = 0; k < 6; ++k) {
        seed = hash_u32(seed + (uint)k);
        shift[k] = (float)(seed >> 8) * (1.0f / 16777216.0f);
    }
    float fn_spec = (float)n_spec, fn_diff = albedo > 0.0f ? (float)n_diff : 0.0f, fn_env = (float)n_env;
    int total = n_spec + (albedo > 0.0f ? n_diff : 0) + n_env;
    float3 sum = (float3)(0.0f);
    for (int i = 0; i < total; ++i) {
        float3 l;
        if (i < n_spec) {
            float2 u = hammersley((uint)i, (uint)n_spec, shift[0], shift[1]);
            float3 hl = ndf == NDF_GGX ? sample_ggx_vndf(v_local, alpha, u) : sample_beckmann(alpha, u);
            float3 h = hl.x * tx + hl.y * ty + hl.z * n;
            l = 2.0f * dot(v, h) * h - v;
        } else if (i < total - n_env) {
            int j = i - n_spec;
            float2 u = hammersley((uint)j, (uint)n_diff, shift[2], shift[3]);
            float rr = sqrt(u.x), phi = 2.0f * PI_F * u.y;
            l = rr * cos(phi) * tx + rr * sin(phi) * ty + sqrt(fmax(1.0f - u.x, 0.0f)) * n;
        } else {
            int j = i - (total - n_env);
            float2 u = hammersley((uint)j, (uint)n_env, shift[4], shift[5]);
            int py = cdf_search(row_cdf, eh, u.x);
            float r0 = row_cdf[py], r1 = row_cdf[py + 1];
            float fy = clamp((u.x - r0) / fmax(r1 - r0, 1e-30f), 0.0f, 1.0f);
            __global const float *crow = col_cdf + py * (ew + 1);
            int px = cdf_search(crow, ew, u.y);
            float c0 = crow[px], c1 = crow[px + 1];
            float fx = clamp((u.y - c0) / fmax(c1 - c0, 1e-30f), 0.0f, 1.0f);
            float3 src = equirect_dir(((float)px + fx) / (float)ew, ((float)py + fy) / (float)eh);
            l = rotate_y(src, rot_c, rot_s);  /* back to world: the inverse of R(-rot) */
        }
        float nl = dot(n, l);
        if (nl <= 0.0f) continue;
        float3 h = normalize(v + l);
        float nh = fmax(dot(n, h), 1e-6f), vh = fmax(dot(v, h), 1e-6f);
        /* the pdf of every strategy at l (balance heuristic) */
        float3 src = rotate_y(l, rot_c, -rot_s);
        float2 uv = dir_to_equirect(src);
        int ex = clamp((int)(uv.x * (float)ew), 0, ew - 1), ey = clamp((int)(uv.y * (float)eh), 0, eh - 1);
        float sin_t = sqrt(fmax(1.0f - src.y * src.y, 1e-12f));
        float pdf = fn_env * env_pdf[ey * ew + ex] / sin_t;
        pdf += fn_spec * spec_pdf(ndf, alpha, nv, nh, vh);
        pdf += fn_diff * nl / PI_F;
        if (!(pdf > 0.0f)) continue;
        float fc;
        float spec = spec_term(ndf, alpha, nv, nl, nh, vh, &fc);
        float brdf_cos = (spec * (f0 + (1.0f - f0) * fc) + albedo / PI_F) * nl;
        float3 radiance = sample_equirect(env, ew, eh, uv.x, uv.y).xyz;
        sum += radiance * (brdf_cos / pdf);
    }
    out[y * width + x] = (float4)(sum, nv);
}

/* -- distance-field soft shadows -------------------------------------------------------------- */

/* Trilinear sample of the (nz, ny, nx) volume at voxel coordinates g (voxel centres at integers). */
inline float volume_at(__global const float *vol, int nx, int ny, int nz, float3 g)
{
    g = clamp(g, (float3)(0.0f), (float3)((float)(nx - 1), (float)(ny - 1), (float)(nz - 1)));
    int x0 = min((int)g.x, nx - 1), y0 = min((int)g.y, ny - 1), z0 = min((int)g.z, nz - 1);
    int x1 = min(x0 + 1, nx - 1), y1 = min(y0 + 1, ny - 1), z1 = min(z0 + 1, nz - 1);
    float fx = g.x - (float)x0, fy = g.y - (float)y0, fz = g.z - (float)z0;
    int sx = 1, sy = nx, sz = nx * ny;
    #define V(i, j, k) vol[(k) * sz + (j) * sy + (i) * sx]
    float c00 = mix(V(x0, y0, z0), V(x1, y0, z0), fx), c10 = mix(V(x0, y1, z0), V(x1, y1, z0), fx);
    float c01 = mix(V(x0, y0, z1), V(x1, y0, z1), fx), c11 = mix(V(x0, y1, z1), V(x1, y1, z1), fx);
    #undef V
    return mix(mix(c00, c10, fy), mix(c01, c11, fy), fz);
}

/* Distance to the object at world point p: the volume inside its box; outside, the distance to the
 * box plus the value at the nearest box point (an upper bound, so the box casts no shadow). */
inline float scene_sdf(__global const float *vol, int nx, int ny, int nz, float3 lo, float3 hi, float h, float3 p)
{
    float3 q = clamp(p, lo, hi);
    float value = volume_at(vol, nx, ny, nz, (q - lo) / h - 0.5f);
    return value + length(p - q);
}

inline float3 sdf_normal(__global const float *vol, int nx, int ny, int nz, float3 lo, float3 hi, float h, float3 p)
{
    float e = 0.5f * h;
    float3 g = (float3)(
        scene_sdf(vol, nx, ny, nz, lo, hi, h, p + (float3)(e, 0.0f, 0.0f)) - scene_sdf(vol, nx, ny, nz, lo, hi, h, p - (float3)(e, 0.0f, 0.0f)),
        scene_sdf(vol, nx, ny, nz, lo, hi, h, p + (float3)(0.0f, e, 0.0f)) - scene_sdf(vol, nx, ny, nz, lo, hi, h, p - (float3)(0.0f, e, 0.0f)),
        scene_sdf(vol, nx, ny, nz, lo, hi, h, p + (float3)(0.0f, 0.0f, e)) - scene_sdf(vol, nx, ny, nz, lo, hi, h, p - (float3)(0.0f, 0.0f, e)));
    float len = length(g);
    return len > 0.0f ? g / len : (float3)(0.0f, 1.0f, 0.0f);
}

/* Visibility toward the light from p: min(k SDF(q) / |q - p|, 1) over the steps of a sphere-traced
 * shadow ray (k <= 0: hard shadow, 0 on a hit and 1 on a miss). */
inline float shadow(__global const float *vol, int nx, int ny, int nz, float3 lo, float3 hi, float h,
                    float3 p, float3 l, float k, float t_max)
{
    float res = 1.0f;
    float t = 2.0f * h;
    for (int i = 0; i < 512 && t < t_max; ++i) {
        float dist = scene_sdf(vol, nx, ny, nz, lo, hi, h, p + t * l);
        if (dist < 0.05f * h) return 0.0f;
        if (k > 0.0f) res = fmin(res, k * dist / t);
        t += fmax(dist, 0.1f * h);
    }
    return clamp(res, 0.0f, 1.0f);
}

/* The ground's checker (squares of side `cell`, 0.7 and 0.8) box-filtered over the pixel's footprint
 * (Quilez, "filtering the checkerboard pattern"): the square wave s(u) = +1 on even, -1 on odd unit
 * squares is -2 dT/du for the triangle wave T(u) = |fract(u / 2) - 1/2|, so its mean over
 * [u - w/2, u + w/2] is 2 (T(u - w/2) - T(u + w/2)) / w; the checker's odd squares cover
 * (1 - mean s_x mean s_z) / 2 of a box (the two axes are independent).
 * The footprint is the box around the plane points of the pixel's edge rays (ray differentials); a
 * pixel whose edge rays pass above the horizon gets the checker's mean. */
inline float ground_ray_hit(float3 eye, float3 right, float3 up, float3 fwd, float tan_half, float aspect,
                            int width, int height, float sx, float sy, float ground, float3 *p)
{
    float px = (2.0f * sx / (float)width - 1.0f) * tan_half * aspect;
    float py = (1.0f - 2.0f * sy / (float)height) * tan_half;
    float3 d = fwd + px * right + py * up;
    if (!(d.y < 0.0f)) return 0.0f;
    *p = eye + ((ground - eye.y) / d.y) * d;
    return 1.0f;
}

inline float filtered_checker(float2 q, float2 w)
{
    w = clamp(w, (float2)(1e-3f), (float2)(1e6f));
    float2 a = 0.5f * (q - 0.5f * w), b = 0.5f * (q + 0.5f * w);
    float2 s = 2.0f * (fabs(a - floor(a) - 0.5f) - fabs(b - floor(b) - 0.5f)) / w;
    return 0.7f + 0.1f * (0.5f - 0.5f * s.x * s.y);
}

inline float ground_checker(float3 eye, float3 right, float3 up, float3 fwd, float tan_half, float aspect,
                            int width, int height, int x, int y, float ground, float3 p, float cell)
{
    float3 l, r, t, b;
    float cx = (float)x + 0.5f, cy = (float)y + 0.5f;
    float hits = ground_ray_hit(eye, right, up, fwd, tan_half, aspect, width, height, cx - 0.5f, cy, ground, &l)
               + ground_ray_hit(eye, right, up, fwd, tan_half, aspect, width, height, cx + 0.5f, cy, ground, &r)
               + ground_ray_hit(eye, right, up, fwd, tan_half, aspect, width, height, cx, cy - 0.5f, ground, &t)
               + ground_ray_hit(eye, right, up, fwd, tan_half, aspect, width, height, cx, cy + 0.5f, ground, &b);
    float2 w = hits < 4.0f ? (float2)(1e6f) : (fabs((r - l).xz) + fabs((b - t).xz)) / cell;
    return filtered_checker(p.xz / cell, w);
}

/* One panel: the object (volume (nz, ny, nx), voxel h, box lo..hi) on the plane y = ground, seen
 * by a pinhole camera (eye, right/up/forward axes, tan_half), lit by directional light l. */
__kernel void preview_sdf(int width, int height, __global const float *vol, int nx, int ny, int nz,
                          float4 lo4, float4 hi4, float h, float ground, float4 light4, float k,
                          float4 eye4, float4 right4, float4 up4, float4 fwd4, float tan_half,
                          __global float4 *out)
{
    int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float3 lo = lo4.xyz, hi = hi4.xyz, l = normalize(light4.xyz), eye = eye4.xyz;
    float aspect = (float)width / (float)height;
    float px = (2.0f * ((float)x + 0.5f) / (float)width - 1.0f) * tan_half * aspect;
    float py = (1.0f - 2.0f * ((float)y + 0.5f) / (float)height) * tan_half;
    float3 d = normalize(fwd4.xyz + px * right4.xyz + py * up4.xyz);
    float extent = length(hi - lo);
    float t_far = length(eye - 0.5f * (lo + hi)) + 2.0f * extent;
    float t_plane = d.y < 0.0f ? (ground - eye.y) / d.y : -1.0f;
    /* sphere-trace the object up to the plane (or past the box) */
    float t = 0.0f, t_end = t_plane > 0.0f ? t_plane : t_far;
    int hit = 0;
    for (int i = 0; i < 512 && t < t_end; ++i) {
        float dist = scene_sdf(vol, nx, ny, nz, lo, hi, h, eye + t * d);
        if (dist < 1e-3f * t + 0.02f * h) { hit = 1; break; }
        t += fmax(dist, 0.05f * h);
    }
    float ambient = 0.15f;
    float4 result;
    if (hit) {
        float3 p = eye + t * d;
        float3 n = sdf_normal(vol, nx, ny, nz, lo, hi, h, p);
        float nl = dot(n, l);
        float vis = nl > 0.0f ? shadow(vol, nx, ny, nz, lo, hi, h, p + n * h, l, k, 4.0f * extent) : 0.0f;
        float shade = ambient + (1.0f - ambient) * fmax(nl, 0.0f) * vis;
        result = (float4)(shade * (float3)(0.85f, 0.55f, 0.35f), -1.0f);
    } else if (t_plane > 0.0f) {
        float3 p = eye + t_plane * d;
        float vis = shadow(vol, nx, ny, nz, lo, hi, h, p, l, k, 4.0f * extent);
        float checker = ground_checker(eye, right4.xyz, up4.xyz, fwd4.xyz, tan_half, aspect, width, height, x, y,
                                       ground, p, 4.0f * h);
        float shade = ambient + (1.0f - ambient) * fmax(l.y, 0.0f) * vis;
        float fade = exp(-fmax(t_plane - t_far * 0.5f, 0.0f) / t_far);  /* fog toward the horizon */
        float3 ground_rgb = shade * checker * (float3)(1.0f);
        result = (float4)(mix((float3)(0.6f, 0.7f, 0.85f), ground_rgb, fade), vis);
    } else {
        result = (float4)(mix((float3)(0.6f, 0.7f, 0.85f), (float3)(0.25f, 0.4f, 0.7f), fmax(d.y, 0.0f)), -1.0f);
    }
    out[y * width + x] = result;
}
