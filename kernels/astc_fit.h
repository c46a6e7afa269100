/* astc_fit.h — the ASTC encoder's numerical fitting (kernels/astc_hdr.cl): the decoder's LNS domain,
 * principal axes, grid weights (least squares, then coordinate descent on the quantized levels) and
 * least-squares endpoints, all over private arrays of at most MAX_TEXELS texels.
 */
#ifndef ENVBAKE_ASTC_FIT_H
#define ENVBAKE_ASTC_FIT_H

#define MAX_TEXELS 36
#define ASTC_HALF_MAX 65504.0f

typedef struct {
    __global const uchar *ise;      /* 243 trit, 125 quint encodings */
    __global const uchar *wrank;    /* per weight range: 65 entries, weight 0..64 -> nearest rank */
    __global const uchar *wunq;     /* per weight range: 32 entries, rank -> weight 0..64 */
    __global const uchar *wcode;    /* per weight range: 32 entries, rank -> code */
    __global const ushort *cq;      /* colour quantization, see quant_color */
    __global const uint *infill;    /* per candidate grid, per texel: 4 grid indices, 4 factors of 16 */
    __global const uint *parts;     /* two-partition patterns: seed, texel mask low, high */
    __global const ushort *reach;   /* per candidate grid, per grid point: the texels it reaches */
} Tables;

/* The decoder's LNS value (0..65535, continuous) of x >= 0: the inverse of its LNS -> half map. */
inline float lns_of(float x)
{
    /* x = (1 + f) 2^e from the float's bits (frexp's pointer output upsets Oclgrind's plugin) */
    int e = ((as_int(x) >> 23) & 0xFF) - 127;
    float f = as_float((as_int(x) & 0x007FFFFF) | 0x3F800000) - 1.0f;
    int denorm = x < 6.103515625e-05f;
    float mt = denorm ? x * 134217728.0f : f * 8192.0f;
    float big = denorm ? 0.0f : (float)(e + 15) * 2048.0f;
    float mm = mt < 1536.0f ? mt * (1.0f / 3.0f) : (mt < 5632.0f ? (mt + 512.0f) * 0.25f : (mt + 2048.0f) * 0.2f);
    return big + mm;
}

/* The float a decoder returns for the 16-bit LNS value c (spec: Weight Application, HDR). */
inline float lns_value(int c)
{
    int e = c >> 11, m = c & 0x7FF;
    int mt = m < 512 ? 3 * m : (m >= 1536 ? 5 * m - 2048 : 4 * m - 512);
    int cf = min((e << 10) + (mt >> 3), 0x7BFF);
    int he = cf >> 10, hm = cf & 0x3FF;
    return he == 0 ? (float)hm * 5.9604645e-08f : ldexp((float)(hm | 0x400), he - 25);
}

/* The 16-bit interpolant of 12-bit endpoints at weights w (0..64, per channel: a second weight
 * plane gives one channel its own). */
inline int3 interp(int3 e0, int3 e1, int3 w)
{
    return ((e0 << 4) * (64 - w) + (e1 << 4) * w + 32) >> 6;
}

/* Per-channel weights: plane 0's w, and plane 1's w2 in channel ccs (-1: one plane). */
inline int3 plane_weights(int w, int w2, int ccs)
{
    return (int3)(ccs == 0 ? w2 : w, ccs == 1 ? w2 : w, ccs == 2 ? w2 : w);
}

inline float texel_error(int3 e0, int3 e1, int3 w, float3 l)
{
    float3 d = convert_float3(interp(e0, e1, w)) - l;
    return dot(d, d);
}

/* The luminance (Rec. 709) a decoder returns for the texel. */
inline float decoded_lum(int3 e0, int3 e1, int3 w)
{
    int3 c = interp(e0, e1, w);
    return 0.2126f * lns_value(c.x) + 0.7152f * lns_value(c.y) + 0.0722f * lns_value(c.z);
}

/* Nearest half float to x (0 <= x <= 65504), as bits. */
inline uint half_bits(float x)
{
    int e = ((as_int(x) >> 23) & 0xFF) - 127;  /* x = (1 + f) 2^e */
    if (x < 6.103515625e-05f)
        return (uint)rint(x * 16777216.0f);
    uint mant = (uint)rint(ldexp(x, 10 - e) - 1024.0f);
    return min((uint)((e + 15) << 10) + mant, 0x7BFFu);
}

inline float half_value(uint h)
{
    uint he = h >> 10, hm = h & 0x3FF;
    return he == 0 ? (float)hm * 5.9604645e-08f : ldexp((float)(hm | 0x400), (int)he - 25);
}

/* The inverse of lns_of for a continuous LNS value. */
inline float lns_to_float(float l)
{
    float big = floor(l / 2048.0f), mm = l - big * 2048.0f;
    float mt = mm < 512.0f ? 3.0f * mm : (mm < 1536.0f ? 4.0f * mm - 512.0f : 5.0f * mm - 2048.0f);
    return big == 0.0f ? mt * 7.4505806e-09f : ldexp(1.0f + mt / 8192.0f, (int)big - 15);
}

/* Weighted moments of texels about a reference point (the block's first texel: sums of squares of
 * LNS values near 6e4 would lose a flat block's covariance to float rounding). */
typedef struct {
    float w;
    float3 s, d, o;  /* sum w x; sum w x*x; sum w (xy, yz, zx) */
} Moments;

inline Moments moments_of(int n, const float3 *L, const float *tw, float3 ref)
{
    Moments m = {0.0f, (float3)(0.0f), (float3)(0.0f), (float3)(0.0f)};
    for (int t = 0; t < n; ++t) {
        float3 x = L[t] - ref;
        m.w += tw[t];
        m.s += tw[t] * x;
        m.d += tw[t] * x * x;
        m.o += tw[t] * x * x.yzx;
    }
    return m;
}

/* The principal axis (power iteration on the covariance, oriented towards brighter), the mean
 * (about ref) and the squared distance of the texels from that line. */
inline float3 moments_axis(Moments m, float3 *mean, float *residual)
{
    float inv = m.w > 0.0f ? 1.0f / m.w : 0.0f;
    float3 c = m.s * inv;
    float3 cd = m.d - m.s * c, co = m.o - m.s * c.yzx;  /* covariance times w: diagonal; xy, yz, zx */
    float3 v = (float3)(0.57735027f);
    float lambda = 0.0f;
    for (int k = 0; k < 6; ++k) {
        float3 r = (float3)(cd.x * v.x + co.x * v.y + co.z * v.z, co.x * v.x + cd.y * v.y + co.y * v.z,
                            co.z * v.x + co.y * v.y + cd.z * v.z);
        lambda = length(r);
        v = lambda > 1e-12f ? r / lambda : v;
    }
    *mean = c;
    *residual = fmax(cd.x + cd.y + cd.z - lambda, 0.0f);
    return v.x + v.y + v.z < 0.0f ? -v : v;
}

/* The weighted mean and principal axis of the texels. */
inline float3 principal_axis(int n, const float3 *L, const float *tw, float3 *mean)
{
    float residual;
    float3 dir = moments_axis(moments_of(n, L, tw, L[0]), mean, &residual);
    *mean += L[0];
    return dir;
}

/* The endpoints of the texels' extent along dir through mean. */
inline void line_extent(int n, const float3 *L, const float *tw, float3 mean, float3 dir, float3 *p0, float3 *p1)
{
    float tmin = 1e30f, tmax = -1e30f;
    for (int t = 0; t < n; ++t) {
        float p = dot(L[t] - mean, dir);
        tmin = tw[t] > 0.0f ? fmin(tmin, p) : tmin;
        tmax = tw[t] > 0.0f ? fmax(tmax, p) : tmax;
    }
    *p0 = clamp(mean + tmin * dir, 0.0f, 65535.0f);
    *p1 = clamp(mean + tmax * dir, 0.0f, 65535.0f);
}

/* Texel weights (0..64) from grid weights by the spec's bilinear infill. */
inline void infill_weights(int n, __global const uint *fill, const int *gw, int *w)
{
    for (int t = 0; t < n; ++t) {
        uint2 f = (uint2)(fill[2 * t], fill[2 * t + 1]);
        int acc = gw[f.x & 0xFF] * (int)(f.y & 0xFF) + gw[(f.x >> 8) & 0xFF] * (int)((f.y >> 8) & 0xFF)
                + gw[(f.x >> 16) & 0xFF] * (int)((f.y >> 16) & 0xFF) + gw[f.x >> 24] * (int)(f.y >> 24);
        w[t] = (acc + 8) >> 4;
    }
}

/* The grid weights' contributions to each texel: f_t = 4 (grid index, factor of 16) pairs. */
inline float infill_float(uint2 f, const float *gv)
{
    return (gv[f.x & 0xFF] * (float)(f.y & 0xFF) + gv[(f.x >> 8) & 0xFF] * (float)((f.y >> 8) & 0xFF)
          + gv[(f.x >> 16) & 0xFF] * (float)((f.y >> 16) & 0xFF) + gv[f.x >> 24] * (float)(f.y >> 24)) * 0.0625f;
}

/* Least-squares grid weights for texel targets u (0..64): steepest descent with exact steps from the
 * infill-weighted means of the texels each grid point reaches. */
inline void lsq_grid(int n, int g, const float *u, const float *tw, __global const uint *fill, int sweeps, float *gv)
{
    float grad[MAX_TEXELS], den[MAX_TEXELS];
    for (int j = 0; j < g; ++j) {
        grad[j] = 0.0f;
        den[j] = 0.0f;
    }
    for (int t = 0; t < n; ++t) {
        uint2 f = (uint2)(fill[2 * t], fill[2 * t + 1]);
        for (int k = 0; k < 4; ++k) {
            int j = (f.x >> (8 * k)) & 0xFF;
            float c = tw[t] * (float)((f.y >> (8 * k)) & 0xFF);
            grad[j] += c * u[t];
            den[j] += c;
        }
    }
    for (int j = 0; j < g; ++j)
        gv[j] = den[j] > 0.0f ? grad[j] / den[j] : 32.0f;
    for (int s = 0; s < sweeps; ++s) {
        float r[MAX_TEXELS];
        for (int j = 0; j < g; ++j)
            grad[j] = 0.0f;
        for (int t = 0; t < n; ++t) {
            uint2 f = (uint2)(fill[2 * t], fill[2 * t + 1]);
            r[t] = tw[t] * (u[t] - infill_float(f, gv));
            for (int k = 0; k < 4; ++k)
                grad[(f.x >> (8 * k)) & 0xFF] += r[t] * (float)((f.y >> (8 * k)) & 0xFF) * 0.0625f;
        }
        float gg = 0.0f, qq = 0.0f;
        for (int j = 0; j < g; ++j)
            gg += grad[j] * grad[j];
        for (int t = 0; t < n; ++t) {
            float q = infill_float((uint2)(fill[2 * t], fill[2 * t + 1]), grad);
            qq += tw[t] * q * q;
        }
        float alpha = qq > 0.0f ? gg / qq : 0.0f;
        for (int j = 0; j < g; ++j)
            gv[j] = clamp(gv[j] + alpha * grad[j], 0.0f, 64.0f);
    }
}

/* Coordinate descent on quantized grid weights: move each one level up or down where that lowers
 * the texels' squared distance to their targets u. reach: per grid point, a count and then
 * (texel | factor << 8) of the texels it reaches, rows of REACH_STRIDE. */
#define REACH_STRIDE (MAX_TEXELS + 1)
inline void refine_ranks(int n, int g, const float *u, const float *tw, __global const uint *fill,
                         __global const ushort *reach, int wr, Tables tb, int *rank, int sweeps)
{
    int levels = ISE_LEVELS[wr];
    float gv[MAX_TEXELS], wt[MAX_TEXELS];
    for (int j = 0; j < g; ++j)
        gv[j] = (float)tb.wunq[wr * 32 + rank[j]];
    for (int t = 0; t < n; ++t)
        wt[t] = infill_float((uint2)(fill[2 * t], fill[2 * t + 1]), gv);
    for (int s = 0; s < sweeps; ++s) {
        for (int j = 0; j < g; ++j) {
            __global const ushort *row = reach + j * REACH_STRIDE;
            int count = row[0];
            float a = 0.0f, b = 0.0f;  /* error change for a step d: 2 d a + d^2 b */
            for (int k = 0; k < count; ++k) {
                int t = row[1 + k] & 0xFF;
                float c = (float)(row[1 + k] >> 8) * 0.0625f;
                a += tw[t] * c * (wt[t] - u[t]);
                b += tw[t] * c * c;
            }
            int r = rank[j];
            float du = (float)tb.wunq[wr * 32 + min(r + 1, levels - 1)] - gv[j];
            float dd = (float)tb.wunq[wr * 32 + max(r - 1, 0)] - gv[j];
            float eu = 2.0f * du * a + du * du * b, ed = 2.0f * dd * a + dd * dd * b;
            int up = eu < fmin(ed, 0.0f), down = !up && ed < 0.0f;
            float d = up ? du : (down ? dd : 0.0f);
            rank[j] = up ? min(r + 1, levels - 1) : (down ? max(r - 1, 0) : r);
            gv[j] += d;
            for (int k = 0; k < count; ++k) {
                int t = row[1 + k] & 0xFF;
                wt[t] += d * (float)(row[1 + k] >> 8) * 0.0625f;
            }
        }
    }
}

/* Grid weights for the ideal texel weights u, quantized (rank per grid point) and decoded to texel
 * weights w by the spec's infill. A full grid takes each texel's nearest level. */
inline void fit_grid(int n, int g, const float *u, const float *tw, __global const uint *fill,
                     __global const ushort *reach, int wr, Tables tb, int sweeps, int *rank, int *w)
{
    float gv[MAX_TEXELS];
    int unq[MAX_TEXELS];
    if (g == n) {
        for (int j = 0; j < g; ++j)
            gv[j] = u[j];
    } else {
        lsq_grid(n, g, u, tw, fill, (n > 16 ? 2 : 1) + sweeps, gv);  /* 4x4: a second step bought 0.01 dB for 8 % */
    }
    for (int j = 0; j < g; ++j)
        rank[j] = tb.wrank[wr * 65 + clamp((int)rint(gv[j]), 0, 64)];
    if (g != n && sweeps > 0)
        refine_ranks(n, g, u, tw, fill, reach, wr, tb, rank, sweeps);
    for (int j = 0; j < g; ++j)
        unq[j] = tb.wunq[wr * 32 + rank[j]];
    if (g == n) {
        for (int t = 0; t < n; ++t)
            w[t] = unq[t];
    } else {
        infill_weights(n, fill, unq, w);
    }
}

/* Least-squares endpoints (16-bit LNS) for fixed texel weights, channel by channel (channel ccs on
 * the second plane's w2); keeps p0, p1 when degenerate. */
inline void refit_endpoints(int n, const float3 *L, const float *tw, const int *w, const int *w2, int ccs,
                            float3 *p0, float3 *p1)
{
    float3 s00 = (float3)(0.0f), s01 = (float3)(0.0f), s11 = (float3)(0.0f);
    float3 r0 = (float3)(0.0f), r1 = (float3)(0.0f);
    for (int t = 0; t < n; ++t) {
        float3 a = convert_float3(plane_weights(w[t], w2[t], ccs)) * (1.0f / 64.0f), b = 1.0f - a;
        s00 += tw[t] * b * b;
        s01 += tw[t] * a * b;
        s11 += tw[t] * a * a;
        r0 += tw[t] * b * L[t];
        r1 += tw[t] * a * L[t];
    }
    float3 det = s00 * s11 - s01 * s01;
    int3 ok = isgreater(det, 1e-3f * (s00 + s11) * (s00 + s11));
    float3 safe = select((float3)(1.0f), det, ok);
    *p0 = select(*p0, clamp((s11 * r0 - s01 * r1) / safe, 0.0f, 65535.0f), ok);
    *p1 = select(*p1, clamp((s00 * r1 - s01 * r0) / safe, 0.0f, 65535.0f), ok);
}

/* Least-squares mode 7 endpoints for fixed texel weights: endpoint 1 = E, endpoint 0 = E - S in
 * every channel, so the texel model is L = E - S (1 - w). */
inline void refit_scale(int n, const float3 *L, const float *tw, const int *w, float3 *p0, float3 *p1)
{
    float n0 = 0.0f, sa = 0.0f, sa2 = 0.0f, sal = 0.0f;
    float3 sl = (float3)(0.0f);
    for (int t = 0; t < n; ++t) {
        float a = 1.0f - (float)w[t] * (1.0f / 64.0f);
        n0 += tw[t];
        sa += tw[t] * a;
        sa2 += tw[t] * a * a;
        sl += tw[t] * L[t];
        sal += tw[t] * a * (L[t].x + L[t].y + L[t].z);
    }
    float den = 3.0f * (sa * sa / n0 - sa2);
    if (n0 > 0.0f && fabs(den) > 1e-6f * n0) {
        float scale = fmax((sal - sa * (sl.x + sl.y + sl.z) / n0) / den, 0.0f);
        float3 e = (sl + scale * sa) / n0;
        *p1 = clamp(e, 0.0f, 65535.0f);
        *p0 = clamp(e - scale, 0.0f, 65535.0f);
    }
}

#endif
