/* prefilter.cl — split-sum specular prefiltering (GGX / Beckmann), diffuse irradiance and SH9.
 *
 * The environment is split on the host into a bounded "rest" (its mip chain is what filtered
 * importance sampling and the windowed sums read) and a short list of "sun" texels whose excess
 * radiance is summed exactly for every output texel, so a sun of 3e4 adds no noise.
 *
 * Lobes: 0 = GGX, 1 = Beckmann (D of n.h, alpha^2 = a2), 2 = cosine (the irradiance's sun sum).
 * Weight of a source direction l for output direction n (n = v = r): D(h) max(n.l, 0), h = normalize(n + l).
 */
#include "common.h"
#include "microfacet.h"

#define LOBE_GGX NDF_GGX
#define LOBE_BECKMANN NDF_BECKMANN
#define LOBE_COSINE 2

/* Lobe weight of source direction l (unit) seen from output direction n (unit). */
inline float lobe_weight(int lobe, float a2, float3 n, float3 l)
{
    float nl = dot(n, l);
    if (nl <= 0.0f)
        return 0.0f;
    /* |n + l|^2 = 2 + 2 n.l, so n.h = (1 + n.l) / |n + l| = sqrt((1 + n.l) / 2). */
    return ndf_eval_cos2(lobe, a2, 0.5f * (1.0f + nl)) * nl;
}

/* Unit direction of texel (i, j) of `face` in an n-face cube. */
inline float3 texel_dir(int face, int i, int j, int n)
{
    float inv = 2.0f / (float)n;
    return normalize(face_dir(face, ((float)i + 0.5f) * inv - 1.0f, ((float)j + 0.5f) * inv - 1.0f));
}

#define LOAD4(p, at) ((float4)((p)[at], (p)[(at) + 1], (p)[(at) + 2], (p)[(at) + 3]))

/* D at four values of (n.h)^2 (see ndf_eval_cos2). */
inline float4 ndf_eval_cos2_4(int lobe, float a2, float4 c2)
{
    if (lobe == LOBE_GGX) {
        float4 d = c2 * (a2 - 1.0f) + 1.0f;
        return a2 / (PI_F * d * d);
    }
    float4 t2 = (1.0f - c2) / c2;
    return exp(-t2 / a2) / (PI_F * a2 * c2 * c2);
}

/* Exact sum over the sun list: sun_dir[k] = (unit direction, solid angle), sun_rgb[k] = excess radiance,
 * sun_count a multiple of 4 (padding weighs zero). Divided by the lobe's full integral `norm`, so it
 * adds to a normalised average. Four entries per step as float4 lanes, in plain arithmetic (PoCL
 * calls dot and fmax out of line). */
inline float4 sun_sum(int lobe, float a2, float3 n, __global const float4 *sun_dir,
                      __global const float4 *sun_rgb, int sun_count, float norm)
{
    float4 sum = (float4)(0.0f);
    const float4 zero4 = (float4)(0.0f);
    for (int k = 0; k < sun_count; k += 4) {
        float4 d0 = sun_dir[k], d1 = sun_dir[k + 1], d2 = sun_dir[k + 2], d3 = sun_dir[k + 3];
        float4 nl = n.x * (float4)(d0.x, d1.x, d2.x, d3.x) + n.y * (float4)(d0.y, d1.y, d2.y, d3.y) +
                    n.z * (float4)(d0.z, d1.z, d2.z, d3.z);
        nl = nl < zero4 ? zero4 : nl;
        float4 w = lobe == LOBE_COSINE ? nl : ndf_eval_cos2_4(lobe, a2, 0.5f + 0.5f * nl) * nl;
        w *= (float4)(d0.w, d1.w, d2.w, d3.w);
        sum += w.x * sun_rgb[k] + w.y * sun_rgb[k + 1] + w.z * sun_rgb[k + 2] + w.w * sun_rgb[k + 3];
    }
    return sum / norm;
}

/* Direction and exact solid angle of every texel of an n-face cube: out[(face * n + j) * n + i] =
 * (unit direction, solid angle). Global size (n, n, 6). */
__kernel void cube_texel_table(int n, __global float4 *out)
{
    int i = get_global_id(0), j = get_global_id(1), face = get_global_id(2);
    out[(face * n + j) * n + i] = (float4)(texel_dir(face, i, j, n), texel_solid_angle(n, i, j));
}

/* Tangent frame from +Y x n: continuous everywhere but at the poles, so faces agree along edges. */
inline void tangent_frame(float3 nrm, float3 *t, float3 *b)
{
    float3 u = cross((float3)(0.0f, 1.0f, 0.0f), nrm);
    float len = length(u);
    *t = len > 1e-6f ? u / len : (float3)(1.0f, 0.0f, 0.0f);
    *b = cross(nrm, *t);
}

/* Filtered importance sampling (Krivanek & Colbert 2008) of the rest chain, plus the exact sun sum.
 * samples[s] = (half-vector in the tangent frame, n.l weight); sample_mip[s] = the rest mip that sample
 * reads, chosen on the host from its pdf and the texel solid angle (the same for every texel, so a
 * whole mip per sample costs no seams; one bilinear read per sample).
 * mips[m] = (offset in texels into `chain`, face size). Output: an n-face level, global size (n, n, 6). */
__kernel void prefilter_fis(__global const float4 *chain, __global const int2 *mips,
                            __global const float4 *samples, __global const int *sample_mip, int sample_count,
                            int lobe, float a2, float norm,
                            __global const float4 *sun_dir, __global const float4 *sun_rgb, int sun_count,
                            int n, __global float4 *out)
{
    int i = get_global_id(0), j = get_global_id(1), face = get_global_id(2);
    float3 nrm = texel_dir(face, i, j, n), t, b;
    tangent_frame(nrm, &t, &b);
    float4 sum = (float4)(0.0f);
    float wsum = 0.0f;
    for (int s = 0; s < sample_count; ++s) {
        float4 h = samples[s];
        float3 hw = h.x * t + h.y * b + h.z * nrm;
        float3 l = 2.0f * h.z * hw - nrm;
        int2 mip = mips[sample_mip[s]];
        sum += h.w * sample_cube(chain + mip.x, mip.y, l);
        wsum += h.w;
    }
    float4 result = sum / wsum + sun_sum(lobe, a2, nrm, sun_dir, sun_rgb, sun_count, norm);
    result.w = 1.0f;
    out[(face * n + j) * n + i] = result;
}

/* Windowed convolution: the lobe-weighted mean over every texel of one rest mip (table from
 * cube_texel_table, values the mip's texels), plus the exact sun sum. Used where the lobe is wide
 * and the output small (rough levels). Global size (n, n, 6). */
__kernel void prefilter_exact(__global const float4 *table, __global const float4 *values, int count,
                              int lobe, float a2, float norm,
                              __global const float4 *sun_dir, __global const float4 *sun_rgb, int sun_count,
                              int n, __global float4 *out)
{
    int i = get_global_id(0), j = get_global_id(1), face = get_global_id(2);
    float3 nrm = texel_dir(face, i, j, n);
    float4 sum = (float4)(0.0f);
    float wsum = 0.0f;
    for (int k = 0; k < count; ++k) {
        float4 d = table[k];
        float w = lobe_weight(lobe, a2, nrm, d.xyz) * d.w;
        sum += w * values[k];
        wsum += w;
    }
    float4 result = sum / wsum + sun_sum(lobe, a2, nrm, sun_dir, sun_rgb, sun_count, norm);
    result.w = 1.0f;
    out[(face * n + j) * n + i] = result;
}

/* Components of d along face f's axis and its gnomonic axes: face coordinates are (d.u, d.v) / d.a
 * (the major-axis table of common.h). */
inline float3 face_axes(int face, float3 d)
{
    switch (face) {
    case 0: return (float3)(-d.z, -d.y, d.x);
    case 1: return (float3)(d.z, -d.y, -d.x);
    case 2: return (float3)(d.x, d.z, d.y);
    case 3: return (float3)(d.x, -d.z, -d.y);
    case 4: return (float3)(d.x, -d.y, d.z);
    default: return (float3)(-d.x, -d.y, -d.z);
    }
}

/* Whether a cap (centre components cu along a face axis u, ca along the face normal a; sin of its
 * radius s) holds directions beyond the face line u-coordinate = x: the plane through that line has
 * unit normal (u - x a) / sqrt(1 + x^2), and a cap reaches past a plane when its centre is within
 * 90 degrees + radius of the normal. */
inline float cap_beyond(float cu, float ca, float s, float x)
{
    return (cu - x * ca) * rsqrt(1.0f + x * x) + s;
}

/* The largest face coordinate in [-1, 1] the cap reaches (bisection to 2^-10, rounded outward), or
 * -2 when it reaches no part of [-1, 1]. */
inline float cap_upper(float cu, float ca, float s)
{
    if (cap_beyond(cu, ca, s, 1.0f) > 0.0f)
        return 1.0f;
    if (cap_beyond(cu, ca, s, -1.0f) <= 0.0f)
        return -2.0f;
    float lo = -1.0f, hi = 1.0f;
    for (int it = 0; it < 11; ++it) {
        float mid = 0.5f * (lo + hi);
        if (cap_beyond(cu, ca, s, mid) > 0.0f)
            lo = mid;
        else
            hi = mid;
    }
    return hi;
}

/* Smoothstep of (c - cap.y) * cap.w clamped to [0, 1]: 1 inside the cap's half radius, 0 outside it.
 * cap = (cos(R / 2), cos R, sin R, 1 / (cos(R / 2) - cos R)); the whole sphere is (-2, -3, 0, 1) and
 * "no cap" (3, 2, 0, 1), so neither needs a branch. */
inline float cap_ramp(float c, float4 cap)
{
    float x = clamp((c - cap.y) * cap.w, 0.0f, 1.0f);
    return x * x * (3.0f - 2.0f * x);
}

/* One scale of the multi-scale windowed convolution. The exact lobe sum is split over scales by a
 * smooth partition of unity in theta = angle(n, l): phi_j = s_j - s_(j-1), s_j = cap_ramp(n.l, cap_j)
 * (prev: the previous scale's cap). Scale j sums its term over the cap theta < R_j on one rest mip
 * (face size m, first texel `base` in `planes`: seven float planes of `stride` values each, texel
 * direction x, y, z, solid angle, radiance r, g, b, of every rest mip concatenated). phi_j
 * vanishes inside R_(j-1) / 2, so away from the finest scale the term varies slowly with n and is
 * evaluated on a coarser output cube, then interpolated (prefilter_combine). Each texel walks the
 * bounding box of its cap on every face it reaches (cmft's windowing).
 * out[out_base + texel] = (sum of L w phi_j over rgb, sum of w phi_j). Global size (n, n, 6). */
__kernel void prefilter_scale(__global const float *planes, int stride, int base, int m,
                              float4 cap, float4 prev, int lobe, float a2, int n, __global float4 *out,
                              int out_base)
{
    int i = get_global_id(0), j = get_global_id(1), face = get_global_id(2);
    __global const float *px = planes + base, *py = px + stride, *pz = py + stride, *pw = pz + stride;
    __global const float *pr = pw + stride, *pg = pr + stride, *pb = pg + stride;
    float3 nrm = texel_dir(face, i, j, n);
    float4 sr = (float4)(0.0f), sg = (float4)(0.0f), sb = (float4)(0.0f), sw = (float4)(0.0f);
    const float4 zero4 = (float4)(0.0f), one4 = (float4)(1.0f);
    int whole = cap.y < -1.5f;
    float reach = cos(acos(clamp(cap.y, -1.0f, 1.0f)) + 0.9553166f);
    for (int f = 0; f < 6; ++f) {
        /* n.l is linear on the face plane, so a face whose four corners lie behind n adds nothing */
        if (dot(nrm, face_dir(f, -1.0f, -1.0f)) <= 0.0f && dot(nrm, face_dir(f, 1.0f, -1.0f)) <= 0.0f &&
            dot(nrm, face_dir(f, -1.0f, 1.0f)) <= 0.0f && dot(nrm, face_dir(f, 1.0f, 1.0f)) <= 0.0f)
            continue;
        int i0 = 0, i1 = m - 1, j0 = 0, j1 = m - 1;
        float3 c = face_axes(f, nrm);  /* (u, v, a) components of n on this face */
        if (!whole) {
            if (c.z < reach)
                continue;  /* the cap cannot reach this face (face pyramid: 54.7 degrees) */
            if (c.z > 0.0f) {
                /* The cap's extent along each face axis: its texels with centres inside lie in this box.
                 * A cap wholly in front of the face plane projects to an ellipse whose extent is the pair
                 * of roots of cap_beyond = 0; otherwise bisect. */
                float s = cap.z, x_lo, x_hi, y_lo, y_hi;
                float den = c.z * c.z - s * s;
                if (den > 1e-3f) {
                    float rx = s * sqrt(fmax(c.z * c.z + c.x * c.x - s * s, 0.0f));
                    float ry = s * sqrt(fmax(c.z * c.z + c.y * c.y - s * s, 0.0f));
                    x_lo = (c.x * c.z - rx) / den, x_hi = (c.x * c.z + rx) / den;
                    y_lo = (c.y * c.z - ry) / den, y_hi = (c.y * c.z + ry) / den;
                } else {
                    x_hi = cap_upper(c.x, c.z, s), x_lo = -cap_upper(-c.x, c.z, s);
                    y_hi = cap_upper(c.y, c.z, s), y_lo = -cap_upper(-c.y, c.z, s);
                }
                if (x_hi < -1.0f || x_lo > 1.0f || y_hi < -1.0f || y_lo > 1.0f)
                    continue;
                float half_m = 0.5f * (float)m;
                i0 = clamp((int)floor((x_lo + 1.0f) * half_m), 0, m - 1);
                i1 = clamp((int)floor((x_hi + 1.0f) * half_m), 0, m - 1);
                j0 = clamp((int)floor((y_lo + 1.0f) * half_m), 0, m - 1);
                j1 = clamp((int)floor((y_hi + 1.0f) * half_m), 0, m - 1);
            }
        }
        /* four texels of a row per step, as float4 lanes (SIMD on CPUs); lanes past the row weigh 0 */
        for (int jj = j0; jj <= j1; ++jj) {
            int row = (f * m + jj) * m;
            for (int ii = i0; ii <= i1; ii += 4) {
                /* plain arithmetic and vector ?: here: PoCL calls clamp/fmax/vload4 out of line */
                int at = row + ii;
                float4 c = nrm.x * LOAD4(px, at) + nrm.y * LOAD4(py, at) + nrm.z * LOAD4(pz, at);
                float4 u1 = (c - cap.y) * cap.w, u0 = (c - prev.y) * prev.w;
                u1 = u1 < zero4 ? zero4 : (u1 > one4 ? one4 : u1);
                u0 = u0 < zero4 ? zero4 : (u0 > one4 ? one4 : u0);
                float4 phi = u1 * u1 * (3.0f - 2.0f * u1) - u0 * u0 * (3.0f - 2.0f * u0);
                float4 cc = c < zero4 ? zero4 : c;
                float4 w = ndf_eval_cos2_4(lobe, a2, 0.5f + 0.5f * cc) * cc * LOAD4(pw, at) * phi;
                int4 lane = (int4)(ii) + (int4)(0, 1, 2, 3);
                w = (lane > (int4)(i1) || phi < zero4) ? zero4 : w;
                sr += w * LOAD4(pr, at);
                sg += w * LOAD4(pg, at);
                sb += w * LOAD4(pb, at);
                sw += w;
            }
        }
    }
    float4 sum = (float4)(dot(sr, (float4)(1.0f)), dot(sg, (float4)(1.0f)), dot(sb, (float4)(1.0f)),
                          dot(sw, (float4)(1.0f)));
    out[out_base + (face * n + j) * n + i] = sum;
}

/* Catmull-Rom weights of the four taps around a sample at fraction t past tap 1. */
inline float4 catmull_rom(float t)
{
    return (float4)(t * (-0.5f + t * (1.0f - 0.5f * t)), 1.0f + t * t * (-2.5f + 1.5f * t),
                    t * (0.5f + t * (2.0f - 1.5f * t)), t * t * (-0.5f + 0.5f * t));
}

/* Seamless bicubic (Catmull-Rom) lookup of an n-face cube at (face, s, t) of dir_to_face: taps off
 * the face come from the neighbour face (cube_texel). A coarse scale's partial sums vary smoothly,
 * and cubic interpolation follows them far closer than bilinear at the same grid. */
inline float4 sample_cube_cubic(__global const float4 *cube, int n, int face, float s, float t)
{
    float x = s * (float)n - 0.5f, y = t * (float)n - 0.5f;
    float x0f = floor(x), y0f = floor(y);
    float4 wx = catmull_rom(x - x0f), wy = catmull_rom(y - y0f);
    int x0 = (int)x0f - 1, y0 = (int)y0f - 1;
    float4 r[4];
    if (x0 >= 0 && y0 >= 0 && x0 + 3 < n && y0 + 3 < n) {  /* interior: plain indexing */
        __global const float4 *p = cube + (face * n + y0) * n + x0;
        for (int b = 0; b < 4; ++b, p += n)
            r[b] = wx.x * p[0] + wx.y * p[1] + wx.z * p[2] + wx.w * p[3];
    } else {
        for (int b = 0; b < 4; ++b)
            r[b] = wx.x * cube_texel(cube, n, face, x0, y0 + b) + wx.y * cube_texel(cube, n, face, x0 + 1, y0 + b) +
                   wx.z * cube_texel(cube, n, face, x0 + 2, y0 + b) + wx.w * cube_texel(cube, n, face, x0 + 3, y0 + b);
    }
    return wy.x * r[0] + wy.y * r[1] + wy.z * r[2] + wy.w * r[3];
}

/* A cascade level: the scales' partial sums (prefilter_scale outputs, concatenated; parts[p] =
 * (offset, face size)) read with seamless bicubic filtering at each texel's direction, plus the
 * exact sun sum, normalised by the summed weight. Global size (n, n, 6). */
__kernel void prefilter_combine(__global const float4 *partials, __global const int2 *parts, int part_count,
                                int lobe, float a2,
                                __global const float4 *sun_dir, __global const float4 *sun_rgb, int sun_count,
                                int n, __global float4 *out)
{
    int i = get_global_id(0), j = get_global_id(1), face = get_global_id(2);
    float3 nrm = texel_dir(face, i, j, n);
    float ds, dt;
    int dface = dir_to_face(nrm, &ds, &dt);
    float4 acc = (float4)(0.0f);
    for (int p = 0; p < part_count; ++p) {
        int2 part = parts[p];
        acc += part.y == n ? partials[part.x + (face * n + j) * n + i] : sample_cube_cubic(partials + part.x, part.y, dface, ds, dt);
    }
    float4 result = (acc + sun_sum(lobe, a2, nrm, sun_dir, sun_rgb, sun_count, 1.0f)) / acc.w;
    result.w = 1.0f;
    out[(face * n + j) * n + i] = result;
}

/* Irradiance E/pi as the exact cosine sum over every texel of an m-face cube, with one look-up per texel
 * row that the terminator crosses. Unclamped, the cosine lobe is linear in l: over any set of texels,
 * sum L (n.l) omega = n . sum M with the moments M = L l omega (per colour channel, a 3-vector). The
 * texels with n.l > 0 are those whose centres lie on one side of a line on each face plane (n.p is
 * affine in the face coordinates), so in each row they are one run from an end of the row (a prefix
 * sum of M gives its sum), and the rows wholly in front are one run of rows (a prefix sum of row totals).
 * So no texel's cosine is taken at a coarse texel's centre, and no mip smears a sun across the horizon:
 * the result is the brute-force sum over the texel centres to float32 rounding (a texel that rounding
 * puts on the wrong side has n.l ~ 0, so it adds ~0 either way).
 *
 * A sum of moments is three float4s, the x, y and z parts of (r, g, b, 0), so n . M is one float4.
 * The row prefix sums P(f, j, k) = sum over i < k of M(f, i, j), k = 0 .. m, start at entry
 * IRR_ROW(m, f, j); then each face's prefix sums of row totals R(f, j) = sum over rows < j of
 * P(f, row, m), j = 0 .. m, from entry IRR_FACE(m, f). */

#define IRR_ROW(m, f, j) (((f) * (m) + (j)) * ((m) + 1))
#define IRR_FACE(m, f) ((6 * (m) + (f)) * ((m) + 1))

inline void store_moment(__global float4 *rows, int entry, float4 x, float4 y, float4 z)
{
    rows[3 * entry] = x, rows[3 * entry + 1] = y, rows[3 * entry + 2] = z;
}

/* The row prefix sums P of the cube at `base` texels into `chain` (face size m; table: its texel
 * directions and solid angles, cube_texel_table). Global size (m, 6). */
__kernel void irradiance_row_sums(__global const float4 *table, __global const float4 *chain, int base, int m,
                                  __global float4 *rows)
{
    int j = get_global_id(0), f = get_global_id(1);
    __global const float4 *dirs = table + (f * m + j) * m, *values = chain + base + (f * m + j) * m;
    int entry = IRR_ROW(m, f, j);
    float4 sx = (float4)(0.0f), sy = (float4)(0.0f), sz = (float4)(0.0f);
    store_moment(rows, entry, sx, sy, sz);
    for (int k = 0; k < m; ++k) {
        float4 d = dirs[k], v = values[k];
        v.w = 0.0f;
        v *= d.w;
        sx += d.x * v, sy += d.y * v, sz += d.z * v;
        store_moment(rows, entry + k + 1, sx, sy, sz);
    }
}

/* The row-total prefix sums R of each face, from irradiance_row_sums. Global size (6). */
__kernel void irradiance_face_sums(int m, __global float4 *rows)
{
    int f = get_global_id(0);
    float4 sx = (float4)(0.0f), sy = (float4)(0.0f), sz = (float4)(0.0f);
    for (int j = 0;; ++j) {
        store_moment(rows, IRR_FACE(m, f) + j, sx, sy, sz);
        if (j == m)
            break;
        int total = 3 * (IRR_ROW(m, f, j) + m);
        sx += rows[total], sy += rows[total + 1], sz += rows[total + 2];
    }
}

/* How many of a row's columns lie at or behind g = 0 (c.x > 0), or in front of it (c.x < 0), where
 * g = 0 at column k; on a level row (not sloped: g = g_row all along it), every column or none. */
inline int row_cut(int sloped, float k, float g_row, int m)
{
    if (!sloped)
        return g_row > 0.0f ? 0 : m;
    return k < 0.0f ? 0 : (k >= (float)m ? m : (int)k + 1);
}

/* n . (sum of moments at `entry`) */
inline float4 moment_along(__global const float4 *rows, int entry, float3 n)
{
    return n.x * rows[3 * entry] + n.y * rows[3 * entry + 1] + n.z * rows[3 * entry + 2];
}

/* Irradiance cube (E/pi, n-face) from the sums above of an m-face cube, plus the exact sun sum.
 * Global size (n, n, 6). */
__kernel void irradiance_rows(__global const float4 *rows, int m,
                              __global const float4 *sun_dir, __global const float4 *sun_rgb, int sun_count,
                              int n, __global float4 *out)
{
    int i = get_global_id(0), j = get_global_id(1), face = get_global_id(2);
    float3 nrm = texel_dir(face, i, j, n);
    float4 sum = (float4)(0.0f);
    float inv = 2.0f / (float)m;
    for (int f = 0; f < 6; ++f) {
        /* n.p at texel (col, row) of face f: g = c.z + c.x sc + c.y tc, sc = (col + 0.5) inv - 1, tc likewise */
        float3 c = face_axes(f, nrm);
        if (c.z + fabs(c.x) + fabs(c.y) <= 0.0f)
            continue;  /* g's largest value on the face (at a corner) is not positive: all behind n */
        /* g = 0 at column k = k0 + dk row: the columns up to there lie behind n where c.x > 0 (the run in
         * front is [cut, m)) and in front where c.x < 0 (the run is [0, cut)). Where |c.x| <= 1e-6, g
         * is taken as level along rows: it varies by 2e-6 at most, so no texel that counts moves side. */
        int sloped = fabs(c.x) > 1e-6f, to_end = !sloped || c.x > 0.0f;
        float k0 = 0.0f, dk = 0.0f;
        int lo = 0, hi = m;  /* rows the line g = 0 may cross; the rows outside lie wholly on one side */
        if (sloped) {
            k0 = -(c.z - c.x - c.y + 0.5f * inv * (c.x + c.y)) / (c.x * inv);
            dk = -c.y / c.x;
            if (dk != 0.0f) {  /* it crosses where 0 <= k < m - 1; a row's margin on each side for rounding */
                float ra = -k0 / dk, rb = ((float)(m - 1) - k0) / dk;
                float first = fmin(ra, rb) - 1.0f, last = fmax(ra, rb) + 2.0f;
                lo = first <= 0.0f ? 0 : (first >= (float)m ? m : (int)first);
                hi = last <= 0.0f ? 0 : (last >= (float)m ? m : (int)last);
            } else if (k0 < 0.0f || k0 >= (float)(m - 1)) {
                lo = hi = 0;  /* the same cut on every row, none partial */
            }
        }
        /* Rows lo .. hi - 1: the sum of P(cut) over them (one look-up a row, no branch); where the run is
         * [cut, m), P(cut) is what the row's total holds besides the run (cut = m: all of it), so it
         * comes off the rows' totals. */
        float4 px = (float4)(0.0f), py = (float4)(0.0f), pz = (float4)(0.0f);
        __global const float4 *p = rows + 3 * IRR_ROW(m, f, lo);
        for (int row = lo; row < hi; ++row, p += 3 * (m + 1)) {
            float tc = ((float)row + 0.5f) * inv - 1.0f;
            int at = 3 * row_cut(sloped, k0 + dk * (float)row, c.z + c.y * tc, m);
            px += p[at], py += p[at + 1], pz += p[at + 2];
        }
        float4 cuts = nrm.x * px + nrm.y * py + nrm.z * pz;
        if (to_end)
            sum += moment_along(rows, IRR_FACE(m, f) + hi, nrm) - moment_along(rows, IRR_FACE(m, f) + lo, nrm) - cuts;
        else
            sum += cuts;
        /* the rows below lo and from hi on: each run of them wholly in front or behind, as its nearest row */
        int full = to_end ? 0 : m;  /* the cut of a row wholly in front */
        for (int side = 0; side < 2; ++side) {
            int start = side ? hi : 0, stop = side ? m : lo;
            if (start >= stop)
                continue;
            int row = side ? start : stop - 1;
            float tc = ((float)row + 0.5f) * inv - 1.0f;
            if (row_cut(sloped, k0 + dk * (float)row, c.z + c.y * tc, m) == full)
                sum += moment_along(rows, IRR_FACE(m, f) + stop, nrm) - moment_along(rows, IRR_FACE(m, f) + start, nrm);
        }
    }
    float4 result = sum / PI_F + sun_sum(LOBE_COSINE, 0.0f, nrm, sun_dir, sun_rgb, sun_count, PI_F);
    result.w = 1.0f;
    out[(face * n + j) * n + i] = result;
}

/* SH9 projection of an n-face cube, one partial sum per texel row (the host adds the rows, so the
 * result has no atomics and a fixed order). out[row * 9 + c] = sum over the row of L * Y_c * omega,
 * Y_c in the order Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, Y20, Y21, Y22, each scale[c] times its polynomial
 * (the constants: envbake/sh.py SH9_SCALE). Global size (n * 6). */
__kernel void project_sh9_rows(__global const float4 *cube, __global const float4 *table,
                               __global const float *scale, int n, __global float4 *out)
{
    int row = get_global_id(0);
    float4 acc[9];
    for (int c = 0; c < 9; ++c)
        acc[c] = (float4)(0.0f);
    for (int i = 0; i < n; ++i) {
        float4 d = table[row * n + i];
        float4 lw = cube[row * n + i] * d.w;
        float x = d.x, y = d.y, z = d.z;
        acc[0] += lw * scale[0];
        acc[1] += lw * (scale[1] * y);
        acc[2] += lw * (scale[2] * z);
        acc[3] += lw * (scale[3] * x);
        acc[4] += lw * (scale[4] * x * y);
        acc[5] += lw * (scale[5] * y * z);
        acc[6] += lw * (scale[6] * (3.0f * z * z - 1.0f));
        acc[7] += lw * (scale[7] * x * z);
        acc[8] += lw * (scale[8] * (x * x - y * y));
    }
    for (int c = 0; c < 9; ++c)
        out[row * 9 + c] = acc[c];
}
