/* astc_hdr.cl — ASTC HDR block encoding, one work-item per block (envbake/astc.py, docs/astc.md).
 *
 * Texels are compared in the decoder's own 16-bit pseudo-logarithmic domain (LNS): an HDR endpoint
 * is interpolated there and then mapped to half float piecewise-linearly, so lns_of(), the inverse
 * of that map, makes the decoded LNS value an exact linear function of the weight and a squared LNS
 * difference a relative error, the kind mPSNR and RMSLE weigh. Each block tries an HDR void-extent
 * (constant) block, the one-partition candidates the host lists (weight grid, weight range, colour
 * range, endpoint modes 7 and 11), and the two-partition candidates on the few partition patterns
 * that best match a two-means clustering of its texels; it keeps the least error.
 */

#include "astc_ise.h"
#include "astc_cem.h"
#include "astc_fit.h"
#include "astc_part.h"

#define ENERGY_SHARE 4.0f
#define ENERGY_MOVES 8

/* A block that holds much more than its share of the level's light keeps its energy: its error
 * gains mu (sum of decoded luminance - target)^2, mu = energy_mu / (the level's light)^2 (energy_mu:
 * the squared LNS error worth all of the level's light), and its final weights move to lower that. */
typedef struct {
    float mu, target;
} Energy;

/* A constant HDR void-extent block of the texels' mean (in LNS), stored as half floats. */
inline float try_void_extent(int n, const float3 *L, const float *tw, float3 mean, uint *blk, float *light)
{
    uint3 h = (uint3)(half_bits(fmin(lns_to_float(mean.x), ASTC_HALF_MAX)), half_bits(fmin(lns_to_float(mean.y), ASTC_HALF_MAX)),
                      half_bits(fmin(lns_to_float(mean.z), ASTC_HALF_MAX)));
    float3 l = (float3)(lns_of(half_value(h.x)), lns_of(half_value(h.y)), lns_of(half_value(h.z)));
    float err = 0.0f;
    for (int t = 0; t < n; ++t) {
        float3 d = l - L[t];
        err += tw[t] * dot(d, d);
    }
    float y = 0.2126f * half_value(h.x) + 0.7152f * half_value(h.y) + 0.0722f * half_value(h.z), w = 0.0f;
    for (int t = 0; t < n; ++t)
        w += tw[t];
    *light = y * w;
    blk[0] = 0xFFFFFFFCu;   /* void-extent, HDR, reserved bits set, no extent (all-ones coordinates) */
    blk[1] = 0xFFFFFFFFu;
    blk[2] = h.x | (h.y << 16);
    blk[3] = h.z | (0x3C00u << 16);
    return err;
}

/* Load block `b` of a (images, height, width, 3) array: LNS texels, weight 0 for the replicated ones. */
inline void load_block(int bw, int bh, int b, __global const float *rgb, int width, int height, int bx_count,
                       int by_count, float3 *L, float *tw)
{
    int per = bx_count * by_count, img = b / per, r = b - img * per, by = r / bx_count, bx = r - by * bx_count;
    for (int t = 0; t < bh; ++t) {
        for (int s = 0; s < bw; ++s) {
            int x = bx * bw + s, y = by * bh + t;
            int xc = min(x, width - 1), yc = min(y, height - 1);
            __global const float *p = rgb + (((long)img * height + yc) * width + xc) * 3;
            float3 v = (float3)(p[0], p[1], p[2]);
            v = select(v, (float3)(0.0f), isnan(v));
            v = clamp(v, 0.0f, ASTC_HALF_MAX);
            L[t * bw + s] = (float3)(lns_of(v.x), lns_of(v.y), lns_of(v.z));
            tw[t * bw + s] = (x < width && y < height) ? 1.0f : 0.0f;
        }
    }
}


/* Endpoints of one partition in its mode: the codes and decoded endpoints. */
inline void encode_endpoints(int cem, float3 p0, float3 p1, int cr, Tables tb, int *codes, int3 *e0, int3 *e1)
{
    if (cem == 7)
        encode_cem7(p0 / 16.0f, p1 / 16.0f, cr, tb.cq, codes, e0, e1);
    else
        encode_cem11(p0 / 16.0f, p1 / 16.0f, cr, tb.cq, codes, e0, e1);
}

inline int cem_values(int cem)
{
    return cem == 7 ? 4 : 6;
}

/* A trial's state: decoded endpoints per partition, colour codes, grid ranks and texel weights of
 * plane 0 (and plane 1: one channel's own; the same as plane 0 with one plane). */
typedef struct {
    int3 e0[MAX_PARTS], e1[MAX_PARTS];
    int codes[12], rank[MAX_TEXELS], rank2[MAX_TEXELS], w[MAX_TEXELS], w2[MAX_TEXELS];
} Trial;

/* Ideal weights (0..64) of each texel on its partition's segment: plane 0 over the channels other
 * than ccs (all, ccs < 0), plane 1 (u2) channel ccs alone. */
inline void ideal_weights(int n, const float3 *L, const uchar *part, const Trial *tr, int ccs, float *u, float *u2)
{
    float3 keep = (float3)(ccs != 0, ccs != 1, ccs != 2), sel = 1.0f - keep;
    float3 o[MAX_PARTS], d[MAX_PARTS];
    float inv[MAX_PARTS], inv2[MAX_PARTS];
    for (int p = 0; p < MAX_PARTS; ++p) {
        o[p] = convert_float3(tr->e0[p] << 4);
        float3 full = convert_float3((tr->e1[p] - tr->e0[p]) << 4);
        d[p] = full * keep;
        float dd = dot(d[p], d[p]), d2 = dot(full, sel);
        inv[p] = dd > 0.0f ? 64.0f / dd : 0.0f;
        inv2[p] = d2 != 0.0f ? 64.0f / d2 : 0.0f;
    }
    for (int t = 0; t < n; ++t) {
        int p = part[t];
        float3 r = L[t] - (p ? o[1] : o[0]);
        u[t] = clamp(dot(r, p ? d[1] : d[0]) * (p ? inv[1] : inv[0]), 0.0f, 64.0f);
        u2[t] = clamp(dot(r, sel) * (p ? inv2[1] : inv2[0]), 0.0f, 64.0f);
    }
}

/* Refit each partition's endpoints to the texel weights, in its mode's own model. */
inline void refit_layout(int n, const float3 *L, const float *tw, const Layout *lay, const int *cems,
                         const Trial *tr, int ccs, float3 *a0, float3 *a1)
{
    for (int p = 0; p < lay->parts; ++p) {
        float pw[MAX_TEXELS];
        for (int t = 0; t < n; ++t)
            pw[t] = lay->part[t] == p ? tw[t] : 0.0f;
        if (cems[p] == 7)
            refit_scale(n, L, pw, tr->w, &a0[p], &a1[p]);
        else
            refit_endpoints(n, L, pw, tr->w, tr->w2, ccs, &a0[p], &a1[p]);
    }
}

/* The block's bits: mode, partitions, endpoint modes, colour values upward, weights downward (two
 * planes interleaved, their channel below them). */
inline void pack_block(int8 cand, const Layout *lay, const Trial *tr, int planes, Tables tb, uint *blk)
{
    int g = cand.s1 * cand.s2, wr = cand.s3, cr = cand.s4, cem0 = cand.s5 & 15, cem1 = (cand.s5 >> 4) & 15;
    int nv = cem_values(cem0) + (lay->parts == 2 ? cem_values(cem1) : 0), wbits = ise_bits(planes * g, wr);
    for (int k = 0; k < 4; ++k)
        blk[k] = 0u;
    put_bits(blk, 0, 11, (uint)cand.s0);
    if (lay->parts == 1) {
        put_bits(blk, 13, 4, (uint)cem0);
        ise_pack(blk, 17, nv, cr, tr->codes, tb.ise);
        if (planes == 2)
            put_bits(blk, 128 - wbits - 2, 2, (uint)lay->ccs);
    } else {
        put_bits(blk, 11, 2, 1u);
        put_bits(blk, 13, 10, lay->seed);
        if (cem0 == cem1) {
            put_bits(blk, 25, 4, (uint)cem0);
        } else {  /* classes 1 (mode 7) and 2 (mode 11): selector 2, a class bit and the low bits each */
            put_bits(blk, 23, 2, 2u);
            put_bits(blk, 25, 1, (uint)(cem0 >> 3));
            put_bits(blk, 26, 1, (uint)(cem1 >> 3));
            put_bits(blk, 27, 2, (uint)(cem0 & 3));
            put_bits(blk, 128 - wbits - 2, 2, (uint)(cem1 & 3));
        }
        ise_pack(blk, 29, nv, cr, tr->codes, tb.ise);
    }
    int wcodes[2 * MAX_TEXELS];
    for (int j = 0; j < g; ++j) {
        int c0 = tb.wcode[wr * 32 + tr->rank[j]], c1 = tb.wcode[wr * 32 + tr->rank2[j]];
        wcodes[planes * j] = c0;
        wcodes[planes * j + planes - 1] = planes == 2 ? c1 : c0;
    }
    put_weights(blk, planes * g, wr, wcodes, tb.ise);
}

/* Decoded luminance and squared LNS error of each texel, their weighted sums in *sum, *lerr. */
inline void texel_state(int n, const float3 *L, const float *tw, const uchar *part, const Trial *tr, int ccs,
                        float *yd, float *el, float *sum, float *lerr)
{
    *sum = 0.0f;
    *lerr = 0.0f;
    for (int t = 0; t < n; ++t) {
        int p = part[t];
        int3 a = p ? tr->e0[1] : tr->e0[0], b = p ? tr->e1[1] : tr->e1[0], w = plane_weights(tr->w[t], tr->w2[t], ccs);
        yd[t] = decoded_lum(a, b, w);
        el[t] = texel_error(a, b, w, L[t]);
        *sum += tw[t] * yd[t];
        *lerr += tw[t] * el[t];
    }
}

/* The weight of texel t with grid weight j at value v (the others as unq). */
inline int weight_with(__global const uint *fill, int t, const int *unq, int j, int v)
{
    uint2 f = (uint2)(fill[2 * t], fill[2 * t + 1]);
    int acc = 0;
    for (int k = 0; k < 4; ++k) {
        int idx = (f.x >> (8 * k)) & 0xFF;
        acc += (idx == j ? v : unq[idx]) * (int)((f.y >> (8 * k)) & 0xFF);
    }
    return (acc + 8) >> 4;
}

/* The change in LNS error and luminance sum if plane 0's grid weight j took value v. */
inline float2 move_effect(const float3 *L, const float *tw, const uchar *part, const Trial *tr, int ccs,
                          __global const uint *fill, __global const ushort *row, const int *unq, int j, int v,
                          const float *yd, const float *el)
{
    float2 d = (float2)(0.0f);
    for (int k = 0; k < row[0]; ++k) {
        int t = row[1 + k] & 0xFF, p = part[t];
        int3 a = p ? tr->e0[1] : tr->e0[0], b = p ? tr->e1[1] : tr->e1[0];
        int3 w = plane_weights(weight_with(fill, t, unq, j, v), tr->w2[t], ccs);
        d += tw[t] * (float2)(texel_error(a, b, w, L[t]) - el[t], decoded_lum(a, b, w) - yd[t]);
    }
    return d;
}

/* Greedy one-level moves of plane 0's grid weights that lower LNS error + mu (energy error)^2, at
 * most `steps`; returns that objective. */
inline float energy_fix(int n, const float3 *L, const float *tw, const uchar *part, Trial *tr, int ccs,
                        __global const uint *fill, __global const ushort *reach, int g, int wr, Tables tb,
                        Energy en, int steps)
{
    float yd[MAX_TEXELS], el[MAX_TEXELS], sum, lerr;
    int unq[MAX_TEXELS], levels = ISE_LEVELS[wr];
    texel_state(n, L, tw, part, tr, ccs, yd, el, &sum, &lerr);
    for (int j = 0; j < g; ++j)
        unq[j] = tb.wunq[wr * 32 + tr->rank[j]];
    for (int s = 0; s < steps; ++s) {
        float de = sum - en.target, best = lerr + en.mu * de * de;
        int bj = -1, bd = 0;
        for (int m = 0; m < 2 * g; ++m) {
            int j = m >> 1, d = (m & 1) ? 1 : -1, r = tr->rank[j] + d;
            if (r < 0 || r >= levels)
                continue;
            float2 e = move_effect(L, tw, part, tr, ccs, fill, reach + j * REACH_STRIDE, unq, j,
                                   tb.wunq[wr * 32 + r], yd, el);
            float obj = lerr + e.x + en.mu * (de + e.y) * (de + e.y);
            bj = obj < best ? j : bj;
            bd = obj < best ? d : bd;
            best = fmin(obj, best);
        }
        if (bj < 0)
            break;
        tr->rank[bj] += bd;
        unq[bj] = tb.wunq[wr * 32 + tr->rank[bj]];
        __global const ushort *row = reach + bj * REACH_STRIDE;
        for (int k = 0; k < row[0]; ++k) {
            int t = row[1 + k] & 0xFF;
            tr->w[t] = weight_with(fill, t, unq, -1, 0);
        }
        texel_state(n, L, tw, part, tr, ccs, yd, el, &sum, &lerr);
    }
    float de = sum - en.target;
    return lerr + en.mu * de * de;
}

/* What a candidate fixes for a trial: its grid, ranges, endpoint modes and tables. */
typedef struct {
    int g, wr, cr, planes, ccs, sweeps;
    int cems[MAX_PARTS];
    __global const uint *fill;
    __global const ushort *reach;
} Shape;

/* Endpoints for the targets a0, a1 (every partition), then each plane's grid weights. */
inline void fit_pass(int n, const float3 *L, const float *tw, const Layout *lay, const Shape *sh, Tables tb,
                     const float3 *a0, const float3 *a1, Trial *tr)
{
    float u[MAX_TEXELS], u2[MAX_TEXELS];
    int off = 0;
    for (int p = 0; p < lay->parts; ++p) {
        encode_endpoints(sh->cems[p], a0[p], a1[p], sh->cr, tb, tr->codes + off, &tr->e0[p], &tr->e1[p]);
        off += cem_values(sh->cems[p]);
    }
    ideal_weights(n, L, lay->part, tr, sh->ccs, u, u2);
    fit_grid(n, sh->g, u, tw, sh->fill, sh->reach, sh->wr, tb, sh->sweeps, tr->rank, tr->w);
    if (sh->planes == 2)
        fit_grid(n, sh->g, u2, tw, sh->fill, sh->reach, sh->wr, tb, sh->sweeps, tr->rank2, tr->w2);
    for (int t = 0; t < n && sh->planes == 1; ++t)
        tr->w2[t] = tr->w[t];
}

/* Energy-driven weight moves, and the same after shifting the brightest partition's endpoints by
 * the LNS step that cancels the block's error in light; the better of the two in *tr. */
inline float keep_energy(int n, const float3 *L, const float *tw, const Layout *lay, const Shape *sh, Tables tb,
                         Energy en, int moves, const float3 *a0, const float3 *a1, Trial *tr)
{
    float light[MAX_PARTS] = {0.0f, 0.0f}, sum = 0.0f;
    for (int t = 0; t < n; ++t) {
        int p = lay->part[t];
        float y = tw[t] * decoded_lum(p ? tr->e0[1] : tr->e0[0], p ? tr->e1[1] : tr->e1[0],
                                      plane_weights(tr->w[t], tr->w2[t], sh->ccs));
        light[p] += y;
        sum += y;
    }
    int q = light[1] > light[0];
    float ratio = 1.0f - (sum - en.target) / fmax(light[q], 1e-30f);
    Trial shifted = *tr;
    float err = energy_fix(n, L, tw, lay->part, tr, sh->ccs, sh->fill, sh->reach, sh->g, sh->wr, tb, en, moves);
    if (ratio > 0.0f && fabs(ratio - 1.0f) > 1e-3f) {
        /* the same weights on endpoints brighter by the ratio (refitting them would undo it) */
        float delta = 2048.0f * log2(ratio);
        int off = q ? cem_values(sh->cems[0]) : 0;
        encode_endpoints(sh->cems[q], clamp(a0[q] + delta, 0.0f, 65535.0f), clamp(a1[q] + delta, 0.0f, 65535.0f),
                         sh->cr, tb, shifted.codes + off, &shifted.e0[q], &shifted.e1[q]);
        float e2 = energy_fix(n, L, tw, lay->part, &shifted, sh->ccs, sh->fill, sh->reach, sh->g, sh->wr, tb, en,
                              moves);
        if (e2 < err) {
            *tr = shifted;
            err = e2;
        }
    }
    return err;
}

/* One candidate on one layout. cand: block mode, grid w, grid h, weight range, colour range,
 * endpoint modes (cem0 | cem1 << 4 | partitions << 8 | (planes - 1) << 12), infill offset, reach
 * offset. refits: rounds of endpoint refitting; moves: energy corrections (weight moves, and an
 * endpoint shift) where > 0. Returns the block's squared LNS error (plus the energy penalty), and
 * where that is below best the block in blk and its decoded light. */
inline float try_candidate(int n, const float3 *L, const float *tw, const Layout *lay, int8 cand, Tables tb,
                           int refits, int moves, Energy en, float best, uint *blk, float *light)
{
    int planes = ((cand.s5 >> 12) & 1) + 1;
    Shape sh = {cand.s1 * cand.s2, cand.s3, cand.s4, planes, planes == 2 ? lay->ccs : -1, refits,
                {cand.s5 & 15, (cand.s5 >> 4) & 15}, tb.infill + 2 * cand.s6, tb.reach + cand.s7 * REACH_STRIDE};
    Trial tr = {{(int3)(0), (int3)(0)}, {(int3)(0), (int3)(0)}};
    float3 a0[MAX_PARTS], a1[MAX_PARTS];
    for (int p = 0; p < lay->parts; ++p) {
        a0[p] = sh.cems[p] == 7 ? lay->q0[p] : (planes == 2 ? lay->d0 : lay->p0[p]);
        a1[p] = sh.cems[p] == 7 ? lay->q1[p] : (planes == 2 ? lay->d1 : lay->p1[p]);
    }
    for (int it = 0; it <= refits; ++it) {
        fit_pass(n, L, tw, lay, &sh, tb, a0, a1, &tr);
        if (it < refits)
            refit_layout(n, L, tw, lay, sh.cems, &tr, sh.ccs, a0, a1);
    }
    float err = 0.0f;
    if (en.mu > 0.0f) {
        err = moves > 0 ? keep_energy(n, L, tw, lay, &sh, tb, en, moves, a0, a1, &tr)
                        : energy_fix(n, L, tw, lay->part, &tr, sh.ccs, sh.fill, sh.reach, sh.g, sh.wr, tb, en, 0);
    } else {
        for (int t = 0; t < n; ++t) {
            int p = lay->part[t];
            err += tw[t] * texel_error(p ? tr.e0[1] : tr.e0[0], p ? tr.e1[1] : tr.e1[0],
                                       plane_weights(tr.w[t], tr.w2[t], sh.ccs), L[t]);
        }
    }
    if (err < best) {  /* only a block that may be kept is packed, and its light summed */
        pack_block(cand, lay, &tr, planes, tb, blk);
        *light = 0.0f;
        for (int t = 0; t < n; ++t) {
            int p = lay->part[t];
            *light += tw[t] * decoded_lum(p ? tr.e0[1] : tr.e0[0], p ? tr.e1[1] : tr.e1[0],
                                          plane_weights(tr.w[t], tr.w2[t], sh.ccs));
        }
    }
    return err;
}

/* The best block so far: its error (with the energy term), decoded light and bits. */
typedef struct {
    float err, light;
    uint blk[4];
} Best;

inline void keep_best(float err, float light, const uint *blk, Best *best)
{
    for (int k = 0; k < 4; ++k)
        best->blk[k] = err < best->err ? blk[k] : best->blk[k];
    best->light = err < best->err ? light : best->light;
    best->err = fmin(err, best->err);
}

/* The two least errors of the first pass: which candidate, on which pattern (-1: one partition). */
typedef struct {
    float err[2];
    int cand[2], pattern[2];
} Picks;

inline void note_pick(Picks *p, float err, int cand, int pattern)
{
    int first = err < p->err[0], second = !first && err < p->err[1];
    p->err[1] = first ? p->err[0] : (second ? err : p->err[1]);
    p->cand[1] = first ? p->cand[0] : (second ? cand : p->cand[1]);
    p->pattern[1] = first ? p->pattern[0] : (second ? pattern : p->pattern[1]);
    p->err[0] = first ? err : p->err[0];
    p->cand[0] = first ? cand : p->cand[0];
    p->pattern[0] = first ? pattern : p->pattern[0];
}

inline int8 candidate(__global const int *cands, int c)
{
    __global const int *r = cands + 8 * c;
    return (int8)(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7]);
}

/* The two-partition candidates, once each, on the ktop patterns that best match a two-means split. */
inline void try_partitions(int n, const float3 *L, const float *tw, const Layout *one, __global const int *cands,
                           int ncands1, int ncands, int npatterns, int ktop, Tables tb, Energy en, Best *best,
                           Picks *picks)
{
    ulong valid = 0;
    for (int t = 0; t < n; ++t)
        valid |= (ulong)(tw[t] > 0.0f) << t;
    int top[MAX_TOP];
    rank_patterns(cluster_mask(n, L, tw, one->p0[0], one->p1[0]), valid, npatterns, MAX_TOP, tb, top);
    rescore_patterns(n, L, tw, MAX_TOP, ktop, tb, top);
    Layout lay;
    uint blk[4];
    float light = 0.0f;
    for (int i = 0; i < ktop; ++i) {
        pattern_layout(n, L, tw, top[i], tb, &lay);
        for (int c = ncands1; c < ncands; ++c) {
            float err = try_candidate(n, L, tw, &lay, candidate(cands, c), tb, 0, 0, en, best->err, blk, &light);
            keep_best(err, light, blk, best);
            note_pick(picks, err, c, top[i]);
        }
    }
}

/* The texels' light, and the energy term of a block that holds more than ENERGY_SHARE times its
 * share of the level's. */
inline Energy block_energy(int n, const float3 *L, const float *tw, float mean_lum, float total_lum, float bias,
                           float energy_mu, float *light)
{
    float texels = 0.0f;
    *light = 0.0f;
    for (int t = 0; t < n; ++t) {
        texels += tw[t];
        *light += tw[t] * dot((float3)(0.2126f, 0.7152f, 0.0722f),
                              (float3)(lns_to_float(L[t].x), lns_to_float(L[t].y), lns_to_float(L[t].z)));
    }
    /* aimed (bias != 0), a listed block keeps its light whatever its share: a small face's blocks */
    Energy en = {*light > ENERGY_SHARE * mean_lum * texels || bias != 0.0f ? energy_mu / (total_lum * total_lum) : 0.0f,
                 *light * (1.0f + bias)};
    return en;
}

/* Every candidate once without refitting; two partitions only where one leaves more than `skip`
 * squared LNS error a texel, on the ktop best patterns; then the two best again with `refits`
 * rounds of endpoint and weight refinement and, in a block that keeps its energy, energy
 * corrections (the best alone where refits is 0). */
inline void encode_block(int bw, int bh, int b, __global const float *rgb, int width, int height, int bx_count,
                         int by_count, __global const int *cands, int ncands1, int ncands, int npatterns,
                         int ktop, Tables tb, int refits, float skip, float mean_lum, float total_lum,
                         float bias, float energy_mu, __global uint *out, __global float *light_out)
{
    int n = bw * bh;
    float3 L[MAX_TEXELS];
    float tw[MAX_TEXELS];
    load_block(bw, bh, b, rgb, width, height, bx_count, by_count, L, tw);
    Layout one, lay;
    make_layout(n, L, tw, 1, 0u, 0ul, &one);
    float light, dl = 0.0f, texels = 0.0f;
    Energy en = block_energy(n, L, tw, mean_lum, total_lum, bias, energy_mu, &light);
    for (int t = 0; t < n; ++t)
        texels += tw[t];
    Best best;
    uint blk[4];
    float3 mean;
    principal_axis(n, L, tw, &mean);
    best.err = try_void_extent(n, L, tw, mean, best.blk, &best.light);
    best.err += en.mu * (best.light - en.target) * (best.light - en.target);
    Picks picks = {{3.4e38f, 3.4e38f}, {-1, -1}, {-1, -1}};
    for (int c = 0; c < ncands1; ++c) {
        float err = try_candidate(n, L, tw, &one, candidate(cands, c), tb, 0, 0, en, best.err, blk, &dl);
        keep_best(err, dl, blk, &best);
        note_pick(&picks, err, c, -1);
    }
    if (ktop > 0 && ncands > ncands1 && best.err > skip * texels)
        try_partitions(n, L, tw, &one, cands, ncands1, ncands, npatterns, ktop, tb, en, &best, &picks);
    for (int k = 0; k < (refits > 0 ? 2 : (en.mu > 0.0f)); ++k) {
        if (picks.cand[k] < 0)
            continue;
        if (picks.pattern[k] >= 0)
            pattern_layout(n, L, tw, picks.pattern[k], tb, &lay);
        float err = try_candidate(n, L, tw, picks.pattern[k] >= 0 ? &lay : &one, candidate(cands, picks.cand[k]),
                                  tb, refits, ENERGY_MOVES, en, best.err, blk, &dl);
        keep_best(err, dl, blk, &best);
    }
    for (int k = 0; k < 4; ++k)
        out[4 * b + k] = best.blk[k];
    light_out[3 * b] = en.mu > 0.0f ? light : 0.0f;  /* the light of a block that keeps it, every block's */
    light_out[3 * b + 1] = best.light - light;         /* light error, */
    light_out[3 * b + 2] = best.err - en.mu * (best.light - en.target) * (best.light - en.target);  /* LNS */
}

/* Both kernels: rgb (images, height, width, 3) float32; count blocks: all images * by_count * bx_count,
 * or those in list. light_out: per block, the light of a block that keeps its energy (else 0), the
 * error of its decoded light and its squared LNS error; bias: blocks that keep their energy aim at
 * their light times (1 + bias). */
#define ASTC_ARGS                                                                                         \
    __global const float *rgb, int width, int height, int bx_count, int by_count, int count,              \
    __global const int *cands, int ncands1, int ncands, __global const uchar *ise,                        \
    __global const uchar *wrank, __global const uchar *wunq, __global const uchar *wcode,                 \
    __global const ushort *cq, __global const uint *infill, __global const ushort *reach,                 \
    __global const uint *parts, int npatterns,                                                            \
    int ktop, int refits, float skip, float mean_lum, float total_lum, float bias, float energy_mu,       \
    __global const int *list, __global uint *out, __global float *light_out
#define ASTC_BODY(BW, BH)                                                                                 \
    int i = get_global_id(0);                                                                             \
    if (i >= count)                                                                                       \
        return;                                                                                           \
    int b = list[0] < 0 ? i : list[i];  /* list: the blocks to encode, or {-1}: all */                    \
    Tables tb = {ise, wrank, wunq, wcode, cq, infill, parts, reach};                                             \
    encode_block(BW, BH, b, rgb, width, height, bx_count, by_count, cands, ncands1, ncands, npatterns,    \
                 ktop, tb, refits, skip, mean_lum, total_lum, bias, energy_mu, out, light_out)

__kernel void astc_hdr_encode_4x4(ASTC_ARGS)
{
    ASTC_BODY(4, 4);
}

__kernel void astc_hdr_encode_6x6(ASTC_ARGS)
{
    ASTC_BODY(6, 6);
}
