/* cubemap.cl — equirect (or cube) source -> cube face texels, and the cube mip chain. */


#include "common.h"

/* Solid-angle density of face point (sc, tc): dOmega/dA = (1 + sc^2 + tc^2)^(-3/2). */
inline float face_jacobian(float sc, float tc)
{
    float r2 = 1.0f + sc * sc + tc * tc;
    return rsqrt(r2 * r2 * r2);
}

/* The same at eight points of a row: one rsqrt call for the eight (PoCL calls it out of line). */
inline float8 face_jacobian8(float8 sc, float tc)
{
    float8 r2 = 1.0f + sc * sc + tc * tc;
    return rsqrt(r2 * r2 * r2);
}

/* floor(x) as an int, exactly, for |x| < 2^31 */
inline int floor_int(float x)
{
    int i = (int)x;
    return (float)i > x ? i - 1 : i;
}

#define TILE 8  /* source pixels per side under a texel's footprint in the equirect fast path */
/* x^2 + z^2 of a unit direction below which (within ~17 degrees of a pole) the equirect map bends
 * too much across a texel for the fast paths' affine footprint */
#define POLAR_RHO2 0.09f
/* Texels from a pole (in face coordinates) within which resample_row8 makes exact lookups: there the
 * map's bend across a texel is a few % of the footprint (0.1 / distance in texels). It sends far
 * fewer texels to exact lookups than POLAR_RHO2 alone would, at the same error near the poles. */
#define POLAR_TEXELS 10.0f

/* The k x k sub-sample grid of texel (i, j): sub-sample (a, b) sits at face coordinates
 * (sc0 + offset(a), tc0 + offset(b)) around the texel centre (sc0, tc0). */
inline float subsample_offset(int a, int k, float inv)
{
    return ((float)a + 0.5f) * (inv / (float)k) - 0.5f * inv;
}

/* Footprint mean by k x k exact direction lookups: any source, any texel. */
inline float4 footprint_mean(__global const float4 *src, int w, int h, int m, int face, float sc0, float tc0,
                             float inv, int k, float cos_r, float sin_r)
{
    float4 sum = (float4)(0.0f);
    float wsum = 0.0f;
    for (int b = 0; b < k; ++b) {
        float tc = tc0 + subsample_offset(b, k, inv);
        for (int a = 0; a < k; ++a) {
            float sc = sc0 + subsample_offset(a, k, inv);
            float wgt = face_jacobian(sc, tc);
            float3 d = rotate_y(normalize(face_dir(face, sc, tc)), cos_r, -sin_r);
            float4 value;
            if (m == 0) {
                float2 uv = dir_to_equirect(d);
                value = sample_equirect(src, w, h, uv.x, uv.y);
            } else {
                value = sample_cube(src, m, d);
            }
            sum += wgt * value;
            wsum += wgt;
        }
    }
    return sum / wsum;
}

/* The same mean for an equirect source, cheaper: the sub-samples' pixel positions come
 * from the texel centre's Jacobian (the map is close to affine across one texel away from the
 * poles), and the few source pixels under the footprint are read once into a private tile.
 * Returns 0 (and leaves *mean alone) near the poles or when the footprint outgrows the tile. */
inline int footprint_mean_tiled(__global const float4 *img, int w, int h, int face, float sc0, float tc0,
                                float inv, int k, float cos_r, float sin_r, float4 *mean)
{
    /* plain arithmetic (PoCL calls length, dot, fabs and floor out of line) */
    float3 p = rotate_y(face_dir(face, sc0, tc0), cos_r, -sin_r);
    float r = sqrt(p.x * p.x + p.y * p.y + p.z * p.z);
    float3 d = p / r;
    float rho2 = d.x * d.x + d.z * d.z;
    if (rho2 < POLAR_RHO2)
        return 0;
    /* d(direction)/d(sc), d/d(tc), then the Jacobian of pixel coordinates (u w, v h). */
    float3 ds = rotate_y(face_dir(face, sc0 + 1.0f, tc0), cos_r, -sin_r) - p;
    float3 dt = rotate_y(face_dir(face, sc0, tc0 + 1.0f), cos_r, -sin_r) - p;
    float3 dds = (ds - d * (d.x * ds.x + d.y * ds.y + d.z * ds.z)) / r;
    float3 ddt = (dt - d * (d.x * dt.x + d.y * dt.y + d.z * dt.z)) / r;
    float2 ju = (float2)(d.x * dds.z - d.z * dds.x, d.x * ddt.z - d.z * ddt.x) * ((float)w / (2.0f * PI_F * rho2));
    float2 jv = (float2)(-dds.y, -ddt.y) * ((float)h / (PI_F * sqrt(rho2)));
    float2 uv = dir_to_equirect(d);
    float cx = uv.x * (float)w - 0.5f, cy = uv.y * (float)h - 0.5f;
    float2 aju = ju < (float2)(0.0f) ? -ju : ju, ajv = jv < (float2)(0.0f) ? -jv : jv;
    float ex = 0.5f * inv * (aju.x + aju.y), ey = 0.5f * inv * (ajv.x + ajv.y);
    int x0 = floor_int(cx - ex), y0 = floor_int(cy - ey);
    int tw = floor_int(cx + ex) + 2 - x0, th = floor_int(cy + ey) + 2 - y0;  /* pixels the taps read */
    if (tw > TILE || th > TILE)
        return 0;
    float4 tile[TILE * TILE];
    for (int q = 0; q < th; ++q) {
        int row = y0 + q;
        row = (row < 0 ? 0 : (row > h - 1 ? h - 1 : row)) * w;
        for (int c = 0; c < tw; ++c) {
            int col = x0 + c;
            col = col < 0 ? col + w : (col >= w ? col - w : col);  /* wrap in u */
            tile[q * TILE + c] = img[row + col];
        }
    }
    /* plain arithmetic in the loop: PoCL calls clamp/floor/mix out of line */
    float4 sum = (float4)(0.0f);
    float wsum = 0.0f;
    float step = inv / (float)k, first = 0.5f * step - 0.5f * inv;
    /* dOmega/dA = (1 + sc^2 + tc^2)^(-3/2) to first order across the texel, scaled to 1 at its centre
     * (the second-order term is below (1.5 inv)^2 / 8 of it, and only weighs taps against each other) */
    float r2c = 1.0f + sc0 * sc0 + tc0 * tc0, gs = -3.0f * sc0 / r2c, gt = -3.0f * tc0 / r2c;
    for (int b = 0; b < k; ++b) {
        float ot = first + (float)b * step;
        for (int a = 0; a < k; ++a) {
            float os = first + (float)a * step;
            float wgt = 1.0f + gs * os + gt * ot;
            float x = cx + ju.x * os + ju.y * ot - (float)x0;
            float y = cy + jv.x * os + jv.y * ot - (float)y0;
            int xi = (int)x, yi = (int)y;  /* x, y >= 0: the tile starts below the footprint */
            xi = xi < 0 ? 0 : (xi > tw - 2 ? tw - 2 : xi);
            yi = yi < 0 ? 0 : (yi > th - 2 ? th - 2 : yi);
            float fx = x - (float)xi, fy = y - (float)yi;
            int o = yi * TILE + xi;
            float4 top = tile[o] + (tile[o + 1] - tile[o]) * fx;
            float4 bottom = tile[o + TILE] + (tile[o + TILE + 1] - tile[o + TILE]) * fx;
            sum += wgt * (top + (bottom - top) * fy);
            wsum += wgt;
        }
    }
    *mean = sum / wsum;
    return 1;
}

/* One output texel = the solid-angle weighted mean of k x k bilinear source lookups over its
 * footprint. The source is an equirect image (w x h) when m == 0, else a cube of face size m
 * (cross/strip inputs). Global size (n, n, 6). */
__kernel void resample_to_cube(__global const float4 *src, int w, int h, int m, int n, int k,
                               float cos_r, float sin_r, __global float4 *out)
{
    int i = get_global_id(0), j = get_global_id(1), face = get_global_id(2);
    float inv = 2.0f / (float)n;
    float sc0 = ((float)i + 0.5f) * inv - 1.0f, tc0 = ((float)j + 0.5f) * inv - 1.0f;
    float4 mean;
    if (m != 0 || !footprint_mean_tiled(src, w, h, face, sc0, tc0, inv, k, cos_r, sin_r, &mean))
        mean = footprint_mean(src, w, h, m, face, sc0, tc0, inv, k, cos_r, sin_r);
    mean.w = 1.0f;  /* sources are opaque: alpha stays exactly 1 */
    out[(face * n + j) * n + i] = mean;
}

/* ---- resample_equirect8: eight texels of a face row per work-item, in float8 lanes ----------- */

/* One bilinear lookup per lane at pixel coordinates (tx, ty) (x > -16), weighted by tw, added to
 * acc0..acc7 and wsum: the positions are SIMD, only the four pixel reads go lane by lane. */
#define LANE_TAP(L) { \
    float4 p00 = img[i00.s##L], p01 = img[i01.s##L], p10 = img[i10.s##L], p11 = img[i11.s##L]; \
    float4 top = p00 + (p01 - p00) * fx.s##L, bottom = p10 + (p11 - p10) * fx.s##L; \
    acc##L += wgt.s##L * (top + (bottom - top) * fy.s##L); }
#define TAP8(tx, ty, tw) { \
    float8 x = (tx), y = (ty), wgt = (tw); \
    int8 xi = convert_int8(x + 16.0f) - 16, yi = convert_int8(y + 16.0f) - 16;  /* floor */ \
    float8 fx = x - convert_float8(xi), fy = y - convert_float8(yi); \
    xi = xi < 0 ? xi + w : (xi >= w ? xi - w : xi);  /* wrap in u */ \
    int8 x1 = xi + 1 >= w ? xi + 1 - w : xi + 1, y1 = yi + 1; \
    yi = yi < 0 ? 0 : (yi > h - 1 ? h - 1 : yi); \
    y1 = y1 < 0 ? 0 : (y1 > h - 1 ? h - 1 : y1); \
    int8 i00 = yi * w + xi, i01 = yi * w + x1, i10 = y1 * w + xi, i11 = y1 * w + x1; \
    LANE_TAP(0) LANE_TAP(1) LANE_TAP(2) LANE_TAP(3) LANE_TAP(4) LANE_TAP(5) LANE_TAP(6) LANE_TAP(7) \
    wsum += wgt; }

/* Lane L's strip of a side-face texel: its 4 rows (from r0) x 4 columns (cols) of pixels, each
 * weighted wp = wq x wx (the strip as a rectangle) + wd x wm (the first-order tilt of its top and
 * bottom), added to acc##L. */
#define LANE_STRIP(L) { \
    float4 strip = 0.0f; \
    for (int q = 0; q < 4; ++q) { \
        int r = r0.s##L + q; \
        r = (r < 0 ? 0 : (r > h - 1 ? h - 1 : r)) * w; \
        strip += wp[q][0].s##L * img[r + cols[0].s##L] + wp[q][1].s##L * img[r + cols[1].s##L] \
               + wp[q][2].s##L * img[r + cols[2].s##L] + wp[q][3].s##L * img[r + cols[3].s##L]; } \
    acc##L += strip; }

/* k x k bilinear taps whose pixels all lie in a window of 3 rows x C columns (C = 4, 6 or 8, from r0,
 * c0 relative to the centre pixel cx_i, cy_i): each tap adds its bilinear weights to the window's,
 * and the pixels are read once at the end (3 C reads a texel, where the taps would make 4 k^2). */
#define WROW4(q) float8 w##q##0 = 0.0f, w##q##1 = 0.0f, w##q##2 = 0.0f, w##q##3 = 0.0f;
#define WROW6(q) WROW4(q) float8 w##q##4 = 0.0f, w##q##5 = 0.0f;
#define WROW8(q) WROW6(q) float8 w##q##6 = 0.0f, w##q##7 = 0.0f;
#define WADD4(q) float8 hy##q = hat8(y - (float)q) * wgt; \
    w##q##0 += hy##q * hx0; w##q##1 += hy##q * hx1; w##q##2 += hy##q * hx2; w##q##3 += hy##q * hx3;
#define WADD6(q) WADD4(q) w##q##4 += hy##q * hx4; w##q##5 += hy##q * hx5;
#define WADD8(q) WADD6(q) w##q##6 += hy##q * hx6; w##q##7 += hy##q * hx7;
#define HX4 float8 hx0 = hat8(x), hx1 = hat8(x - 1.0f), hx2 = hat8(x - 2.0f), hx3 = hat8(x - 3.0f);
#define HX6 HX4 float8 hx4 = hat8(x - 4.0f), hx5 = hat8(x - 5.0f);
#define HX8 HX6 float8 hx6 = hat8(x - 6.0f), hx7 = hat8(x - 7.0f);
#define WINDOW_TAPS(C) { \
    WROW##C(0) WROW##C(1) WROW##C(2) \
    float8 x_org = cx_f - convert_float8(c0), y_org = cy_f - convert_float8(r0); \
    float8 dx = jux * step, dy = jvx * step, dw = gs * step;  /* from one lookup of a row to the next */ \
    for (int b = 0; b < k; ++b) { \
        float ot = first + (float)b * step; \
        float8 x = x_org + juy * ot + jux * first, y = y_org + jvy * ot + jvx * first; \
        float8 wgt = 1.0f + gt * ot + gs * first; \
        for (int a = 0; a < k; ++a) { \
            HX##C \
            { WADD##C(0) WADD##C(1) WADD##C(2) } \
            x += dx; y += dy; wgt += dw; } } \
    wsum = (float)(k * k);  /* the offsets are symmetric: the tilt terms sum to 0 */ \
    int8 win_cols[C]; \
    for (int c = 0; c < C; ++c) { \
        int8 col = cx_i + c0 + c; \
        win_cols[c] = col < 0 ? col + w : (col >= w ? col - w : col); } \
    int8 win_r0 = cy_i + r0; \
    LANE_WINDOW(0, C) LANE_WINDOW(1, C) LANE_WINDOW(2, C) LANE_WINDOW(3, C) \
    LANE_WINDOW(4, C) LANE_WINDOW(5, C) LANE_WINDOW(6, C) LANE_WINDOW(7, C) }
#define WIN_ROW4(L, q) \
    sum += (w##q##0).s##L * img[r + win_cols[0].s##L] + (w##q##1).s##L * img[r + win_cols[1].s##L] \
         + (w##q##2).s##L * img[r + win_cols[2].s##L] + (w##q##3).s##L * img[r + win_cols[3].s##L];
#define WIN_ROW6(L, q) WIN_ROW4(L, q) \
    sum += (w##q##4).s##L * img[r + win_cols[4].s##L] + (w##q##5).s##L * img[r + win_cols[5].s##L];
#define WIN_ROW8(L, q) WIN_ROW6(L, q) \
    sum += (w##q##6).s##L * img[r + win_cols[6].s##L] + (w##q##7).s##L * img[r + win_cols[7].s##L];
#define WIN_ROW(L, q, C) { \
    int r = win_r0.s##L + q; \
    r = (r < 0 ? 0 : (r > h - 1 ? h - 1 : r)) * w; \
    WIN_ROW##C(L, q) }
#define LANE_WINDOW(L, C) { \
    float4 sum = 0.0f; \
    WIN_ROW(L, 0, C) WIN_ROW(L, 1, C) WIN_ROW(L, 2, C) \
    acc##L += sum; }

#define LANE_STORE(L) mean[L] = (float4)(acc##L.xyz / wsum.s##L, 1.0f)

/* The largest of eight lanes. */
inline float max8(float8 v)
{
    float4 m4 = fmax(v.lo, v.hi);
    float2 m2 = fmax(m4.lo, m4.hi);
    return fmax(m2.x, m2.y);
}

/* Integral of the unit hat max(0, 1 - |t|) from -1 to t: the weight a bilinear lookup gives a
 * pixel, integrated along one axis. */
inline float8 hat_cdf8(float8 t)
{
    t = t < -1.0f ? -1.0f : (t > 1.0f ? 1.0f : t);
    return 0.5f + t * (1.0f - 0.5f * abs8(t));
}

/* Integral of t max(0, 1 - |t|) from -1 to t. */
inline float8 hat_moment8(float8 t)
{
    t = t < -1.0f ? -1.0f : (t > 1.0f ? 1.0f : t);
    return t * t * (0.5f - abs8(t) * (1.0f / 3.0f)) - (1.0f / 6.0f);
}

/* The unit hat max(0, 1 - |t|). */
inline float8 hat8(float8 t)
{
    t = 1.0f - abs8(t);
    return t > 0.0f ? t : (float8)(0.0f);  /* a max, without the call fmax would be on PoCL */
}

/* The k x k lookups of eight texels at pixel positions (cx, cy) + J (os, ot), for J the Jacobian
 * (jux juy; jvx jvy) and (os, ot) the sub-texel offsets, weighted 1 + gs os + gt ot, into
 * mean[0..7]: the polar faces, and side-face footprints over 2 pixels tall. Where the taps of all
 * eight stay in 3 x 4, 3 x 6 or 3 x 8 pixels (most of the polar faces' groups), the window way
 * (WINDOW_TAPS): the same sums in another order, each pixel read once for the eight lanes. */
inline void affine_taps8(__global const float4 *img, int w, int h, int k, float inv, float8 cx, float8 cy,
                         float8 jux, float8 juy, float8 jvx, float8 jvy, float8 gs, float8 gt, float4 *mean)
{
    float4 acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f, acc4 = 0.0f, acc5 = 0.0f, acc6 = 0.0f, acc7 = 0.0f;
    float8 wsum = 0.0f;
    float step = inv / (float)k, first = 0.5f * step - 0.5f * inv;
    /* the taps' reach in pixels either side of the centre, and the window of pixels it covers */
    float8 reach_x = -first * (abs8(jux) + abs8(juy)), reach_y = -first * (abs8(jvx) + abs8(jvy));
    int8 cx_i = convert_int8(cx + 16.0f) - 16, cy_i = convert_int8(cy + 16.0f) - 16;  /* floor */
    float8 cx_f = cx - convert_float8(cx_i), cy_f = cy - convert_float8(cy_i);
    int8 c0 = convert_int8(cx_f - reach_x + 16.0f) - 16, r0 = convert_int8(cy_f - reach_y + 16.0f) - 16;
    int8 c1 = convert_int8(cx_f + reach_x + 16.0f) - 16, r1 = convert_int8(cy_f + reach_y + 16.0f) - 16;
    float cols = max8(convert_float8(c1 - c0)), rows = max8(convert_float8(r1 - r0));
    if (rows <= 1.0f && cols <= 2.0f)
        WINDOW_TAPS(4)
    else if (rows <= 1.0f && cols <= 4.0f)
        WINDOW_TAPS(6)
    else if (rows <= 1.0f && cols <= 6.0f)
        WINDOW_TAPS(8)
    else {
        for (int b = 0; b < k; ++b) {
            float ot = first + (float)b * step;
            for (int a = 0; a < k; ++a) {
                float os = first + (float)a * step;
                TAP8(cx + jux * os + juy * ot, cy + jvx * os + jvy * ot, 1.0f + gs * os + gt * ot)
            }
        }
    }
    LANE_STORE(0); LANE_STORE(1); LANE_STORE(2); LANE_STORE(3);
    LANE_STORE(4); LANE_STORE(5); LANE_STORE(6); LANE_STORE(7);
}

/* The mean of the bilinear source over each texel's footprint, weighted by solid angle, three ways:
 *  - within POLAR_TEXELS texels of a pole (and within POLAR_RHO2; any lane): k x k exact
 *    direction lookups;
 *  - side faces, footprints under 2 pixels tall: u depends on sc alone, so the footprint is a
 *    parallelogram with vertical sides, the image of [x0, x1] x [y0, y1] sheared by `slope`. Its
 *    integral is exact in y and in x over each pixel's hat, and to first order in the shear:
 *    pixel (r, c) weighs M0_c dH_r + M1_c dD_r, from the hat's integral and first moment across
 *    the columns and its integral and value at the ends of the rows. One strip up to 2 pixels
 *    wide (more beyond) reads 4 x 4 pixels per texel: fewer reads than k x k lookups, and closer to
 *    the exact integral (docs/cubemap.md). On the polar faces a footprint's edges slant both ways:
 *    strips there would need several times as many to match the lookups' error;
 *  - elsewhere: k x k lookups along the texel centre's Jacobian (the map is close to affine there),
 *    affine_taps8.
 * Row j of a face, texels i0..i0 + 7, into mean[0..7]. */
inline void resample_row8(__global const float4 *img, int w, int h, int n, int k, float cos_r, float sin_r,
                          int face, int i0, int j, float4 *mean)
{
    float inv = 2.0f / (float)n;
    float8 sc0 = ((float8)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f) + ((float)i0 + 0.5f)) * inv - 1.0f;
    float tc0 = ((float)j + 0.5f) * inv - 1.0f;
    /* face_dir is linear in (sc, tc): p = f0 + sc es + tc et, and es, et are d(p)/d(sc), d(p)/d(tc) */
    float3 f0 = rotate_y(face_dir(face, 0.0f, 0.0f), cos_r, -sin_r);
    float3 es = rotate_y(face_dir(face, 1.0f, 0.0f), cos_r, -sin_r) - f0;
    float3 et = rotate_y(face_dir(face, 0.0f, 1.0f), cos_r, -sin_r) - f0;
    float8 px = f0.x + es.x * sc0 + et.x * tc0, py = f0.y + es.y * sc0 + et.y * tc0;
    float8 pz = f0.z + es.z * sc0 + et.z * tc0;
    float8 rinv = rsqrt(px * px + py * py + pz * pz);
    float8 dx = px * rinv, dy = py * rinv, dz = pz * rinv;
    float8 rho2 = dx * dx + dz * dz;
    float4 acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f, acc4 = 0.0f, acc5 = 0.0f, acc6 = 0.0f, acc7 = 0.0f;
    float8 wsum = 0.0f;
    float step = inv / (float)k, first = 0.5f * step - 0.5f * inv;

    float polar_rho = POLAR_TEXELS * inv;
    if (-max8(-rho2) < fmin(POLAR_RHO2, polar_rho * polar_rho)) {  /* exact lookups, weighted by dOmega/dA = (1 + sc^2 + tc^2)^(-3/2) */
        for (int b = 0; b < k; ++b) {
            float tc = tc0 + first + (float)b * step;
            for (int a = 0; a < k; ++a) {
                float8 sc = sc0 + (first + (float)a * step);
                float8 qx = f0.x + es.x * sc + et.x * tc, qy = f0.y + es.y * sc + et.y * tc;
                float8 qz = f0.z + es.z * sc + et.z * tc;
                float8 qinv = rsqrt(qx * qx + qy * qy + qz * qz), jac = rsqrt(1.0f + sc * sc + tc * tc);
                float8 ex = qx * qinv, ey = qy * qinv, ez = qz * qinv;
                TAP8((0.5f + atan2_8(ez, ex) * (0.5f / PI_F)) * (float)w - 0.5f,
                     atan2_8(sqrt(ex * ex + ez * ez), ey) * ((float)h / PI_F) - 0.5f, jac * jac * jac)
            }
        }
    } else {
        /* the Jacobian of pixel coordinates (u w, v h) with respect to (sc, tc), as in footprint_mean_tiled */
        float8 dse = (es.x * dx + es.y * dy + es.z * dz), dte = (et.x * dx + et.y * dy + et.z * dz);
        float8 dsx = (es.x - dx * dse) * rinv, dsy = (es.y - dy * dse) * rinv, dsz = (es.z - dz * dse) * rinv;
        float8 dtx = (et.x - dx * dte) * rinv, dty = (et.y - dy * dte) * rinv, dtz = (et.z - dz * dte) * rinv;
        float8 rho = sqrt(rho2);
        float8 su = (float)w / (2.0f * PI_F) / rho2, sv = -(float)h / PI_F / rho;
        float8 jux = (dx * dsz - dz * dsx) * su, juy = (dx * dtz - dz * dtx) * su;
        float8 jvx = dsy * sv, jvy = dty * sv;
        float8 cx = (0.5f + atan2_8(dz, dx) * (0.5f / PI_F)) * (float)w - 0.5f;
        float8 cy = atan2_8(rho, dy) * ((float)h / PI_F) - 0.5f;
        /* dOmega/dA to first order across the texel, 1 at its centre (see footprint_mean_tiled) */
        float8 r2c = 1.0f + sc0 * sc0 + tc0 * tc0, gs = -3.0f * sc0 / r2c, gt = -3.0f * tc0 / r2c;
        float8 height = inv * abs8(jvy), width = inv * abs8(jux);
        if (face != 2 && face != 3 && max8(height) < 2.0f) {
            int m = (int)(0.5f * max8(width)) + 1;  /* strips, each under two pixels wide */
            width /= (float)m;
            float8 inv_height = 1.0f / height, inv_width = 1.0f / width, slope = jvx / jux;
            /* pixel positions relative to the pixel under the centre: float32 keeps 1e-7 of a pixel
             * there, where absolute ones (up to w) would lose 1e-4 of each hat integral */
            int8 cx_i = convert_int8(cx + 16.0f) - 16, cy_i = convert_int8(cy + 16.0f) - 16;  /* floor */
            float8 cx_f = cx - convert_float8(cx_i), cy_f = cy - convert_float8(cy_i);
            for (int a = 0; a < m; ++a) {
                float os = ((float)a + 0.5f) * (inv / (float)m) - 0.5f * inv;
                float8 wstrip = 1.0f + gs * os, wrow = wstrip * inv_height;
                float8 xc = cx_f + jux * os, yc = cy_f + jvx * os;
                float8 x0 = xc - 0.5f * width, x1 = xc + 0.5f * width;
                float8 y0 = yc - 0.5f * height, y1 = yc + 0.5f * height;
                int8 c0 = convert_int8(x0 + 16.0f) - 16, r0 = convert_int8(y0 + 16.0f) - 16;  /* floor */
                float8 wx[4], wm[4], wq[4], wd[4];
                int8 cols[4];
                for (int c = 0; c < 4; ++c) {
                    float8 centre = convert_float8(c0 + c);
                    float8 m0 = hat_cdf8(x1 - centre) - hat_cdf8(x0 - centre);
                    wx[c] = m0 * inv_width;
                    wm[c] = (hat_moment8(x1 - centre) - hat_moment8(x0 - centre) + (centre - xc) * m0) * inv_width;
                    int8 col = cx_i + c0 + c;
                    cols[c] = col < 0 ? col + w : (col >= w ? col - w : col);  /* wrap in u */
                }
                for (int q = 0; q < 4; ++q) {
                    float8 centre = convert_float8(r0 + q);
                    wq[q] = (hat_cdf8(y1 - centre) - hat_cdf8(y0 - centre)) * wrow;
                    wd[q] = slope * (hat8(y1 - centre) - hat8(y0 - centre)) * wrow;
                }
                r0 += cy_i;
                float8 wp[4][4];  /* each pixel's weight, all eight lanes at once */
                for (int q = 0; q < 4; ++q)
                    for (int c = 0; c < 4; ++c)
                        wp[q][c] = wq[q] * wx[c] + wd[q] * wm[c];
                LANE_STRIP(0) LANE_STRIP(1) LANE_STRIP(2) LANE_STRIP(3)
                LANE_STRIP(4) LANE_STRIP(5) LANE_STRIP(6) LANE_STRIP(7)
                wsum += wstrip;
            }
        } else {
            affine_taps8(img, w, h, k, inv, cx, cy, jux, juy, jvx, jvy, gs, gt, mean);
            return;
        }
    }
    LANE_STORE(0); LANE_STORE(1); LANE_STORE(2); LANE_STORE(3);
    LANE_STORE(4); LANE_STORE(5); LANE_STORE(6); LANE_STORE(7);
}

/* Above this face size, the mip weights are the solid-angle density at each texel's centre: the
 * weight ratios within a 2 x 2 block then differ from exact solid angles' by about 0.6 n^-3
 * (1e-6 at n = 128), and the exact formula would cost most of a large step on a CPU. */
#define EXACT_WEIGHTS_MAX 64

/* Solid angle of texel (i, j) of an n-face, up to a factor common to the whole face. */
inline float texel_weight(int n, int i, int j)
{
    if (n <= EXACT_WEIGHTS_MAX)
        return texel_solid_angle(n, i, j);
    float inv = 2.0f / (float)n;
    return face_jacobian(((float)i + 0.5f) * inv - 1.0f, ((float)j + 0.5f) * inv - 1.0f);
}

/* Rows 2 j2 and 2 j2 + 1, texels i0..i0 + 7, of level 0 (float4, or with level0_half the rgba16f
 * bits), and their four texels of level 1 as cube_downsample makes them: as float4 in level1 with
 * mip1 & 1, as rgba16f bits in level1_half with mip1 & 2. So the level 0 of a full-size half file
 * is never held in float32 (100 MB at 1024², and a pass to convert it), nor is its level 1
 * converted after. Global size (n / 8, n / 2, faces) from face face0 (a face a launch, so that
 * each can be written out while the next bakes), n a multiple of 8. */
__kernel void resample_equirect8(__global const float4 *img, int w, int h, int n, int k,
                                 float cos_r, float sin_r, __global float4 *out, int level0_half,
                                 __global float4 *level1, __global half *level1_half, int mip1, int face0)
{
    int i0 = 8 * get_global_id(0), j2 = get_global_id(1), face = face0 + get_global_id(2);
    float4 mean[2][8];
    for (int r = 0; r < 2; ++r) {
        resample_row8(img, w, h, n, k, cos_r, sin_r, face, i0, 2 * j2 + r, mean[r]);
        size_t row = ((size_t)face * n + 2 * j2 + r) * n + i0;
        for (int l = 0; l < 8; ++l) {
            if (level0_half)
                store_half4(mean[r][l], row + l, (__global half *)out);
            else
                out[row + l] = mean[r][l];
        }
    }
    if (mip1) {
        int half_n = n >> 1;
        float w[2][8];  /* texel_weight of the 2 x 8 texels, a row at a time past EXACT_WEIGHTS_MAX */
        for (int r = 0; r < 2; ++r) {
            if (n > EXACT_WEIGHTS_MAX) {
                float inv = 2.0f / (float)n, tc = ((float)(2 * j2 + r) + 0.5f) * inv - 1.0f;
                float8 sc = ((float8)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f) + ((float)i0 + 0.5f)) * inv - 1.0f;
                vstore8(face_jacobian8(sc, tc), 0, w[r]);
            } else {
                for (int l = 0; l < 8; ++l)
                    w[r][l] = texel_weight(n, i0 + l, 2 * j2 + r);
            }
        }
        for (int q = 0; q < 4; ++q) {
            int i = (i0 >> 1) + q;
            float w00 = w[0][2 * q], w10 = w[0][2 * q + 1], w01 = w[1][2 * q], w11 = w[1][2 * q + 1];
            float wsum = w00 + w10 + w01 + w11;
            float4 mean1 = (w00 * mean[0][2 * q] + w10 * mean[0][2 * q + 1] + w01 * mean[1][2 * q]
                            + w11 * mean[1][2 * q + 1]) / wsum;
            size_t at = ((size_t)face * half_n + j2) * half_n + i;
            if (mip1 & 1)
                level1[at] = mean1;
            if (mip1 & 2)
                store_half4(mean1, at, level1_half);
        }
    }
}

/* Next mip level: each texel is the solid-angle weighted mean of its 2 x 2 children, so the
 * level keeps the energy of the one above it. The weights are the same on every face, so one
 * work-item does all six. Global size (n/2, n/2) or (n/2, n/2, 1) with n the source size. */
__kernel void cube_downsample(__global const float4 *src, int n, __global float4 *out)
{
    int i = get_global_id(0), j = get_global_id(1);
    int half_n = n >> 1;
    float w00 = texel_weight(n, 2 * i, 2 * j), w10 = texel_weight(n, 2 * i + 1, 2 * j);
    float w01 = texel_weight(n, 2 * i, 2 * j + 1), w11 = texel_weight(n, 2 * i + 1, 2 * j + 1);
    float wsum = w00 + w10 + w01 + w11;
    for (int face = 0; face < 6; ++face) {
        __global const float4 *p = src + (face * n + 2 * j) * n + 2 * i;
        out[(face * half_n + j) * half_n + i] = (w00 * p[0] + w10 * p[1] + w01 * p[n] + w11 * p[n + 1]) / wsum;
    }
}
