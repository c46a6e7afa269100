/* lut.cl — the split-sum BRDF LUT (A, B) by per-texel Gauss–Legendre quadrature over the half vector.
 *
 * Texel (i, j): n.v = mu = (i + 0.5)/N, perceptual roughness r = (j + 0.5)/N, alpha = r^2.
 * With v = (sqrt(1 - mu^2), 0, mu) and h at polar angle theta, azimuth phi:
 *   A + B = (1/pi) Int du Int_0^phimax dphi  G vh / (mu nh),   u = CDF of D(h) nh,
 * weighted by (1 - Fc) for A and Fc = (1 - vh)^5 for B. The reflected l = 2 (v.h) h - v stays above
 * the horizon for cos(phi) > c0(theta) = mu (tan^2 - 1) / (2 tan sin_v), so phi runs over [0, pi] while
 * theta < theta1 = pi/4 - theta_v/2, over [0, acos c0] up to theta2 = pi/4 + theta_v/2, and the
 * integrand is zero beyond. Cutting phi there keeps every integrand smooth, which is what lets a few
 * nodes reach 1e-3 where plain Hammersley sampling is off by 2e-2 at grazing angles.
 *
 * theta is integrated in x = ln tan(theta): the NDF is a bump of width ~1 around ln(alpha) there, the
 * horizon features at x1 = ln tan(theta1), x2 = -x1 are scale-free, and du = weight(x) dx. The x range
 * [ln(alpha) - 5, x2] (Beckmann: up to ln(alpha) + 1.5, beyond which its mass is < 1e-9) is cut at x1
 * and ln(alpha) +- 1 into panels no wider than panel_width, each a Gauss–Legendre rule; panels that
 * end at x1 or x2, where phimax has a square-root end, use t^2 node clustering. The mass below
 * ln(alpha) - 5 (< 5e-5) takes the integrand's theta -> 0 value.
 */

#include "common.h"
/* NDF_GGX, NDF_BECKMANN: the ids of envbake.constants.NDF_IDS */
#include "microfacet.h"

#define GEOMETRY_CORRELATED 0
#define MAX_BREAKS 5

/* Eight theta_h nodes go through each step together as one float8: every node of a panel does the
 * same arithmetic, so CPU drivers get SIMD lanes out of it and GPUs lose nothing. */
typedef float8 lanes;

/* cos(p) for p in [0, pi] by its Taylor polynomial to degree 16 (error < 2e-7 there): a few
 * multiply-adds, much cheaper than cos() on CPU drivers, and this is the innermost loop. */
inline lanes cos_0_pi(lanes p)
{
    lanes q = p * p;
    lanes c = -4.7794773e-14f;
    c = c * q + 1.1470745e-11f;
    c = c * q - 2.0876757e-09f;
    c = c * q + 2.7557319e-07f;
    c = c * q - 2.4801587e-05f;
    c = c * q + 1.3888889e-03f;
    c = c * q - 4.1666668e-02f;
    c = c * q + 0.5f;
    return 1.0f - c * q;
}

/* acos(c) for c in [-1, 1]: Abramowitz & Stegun 4.4.46 (error < 2e-8 on [0, 1]) and acos(-c) = pi - acos(c). */
inline lanes acos_poly(lanes c)
{
    lanes a = fabs(c);
    lanes p = -0.0012624911f;
    p = p * a + 0.0066700901f;
    p = p * a - 0.0170881256f;
    p = p * a + 0.0308918810f;
    p = p * a - 0.0501743046f;
    p = p * a + 0.0889789874f;
    p = p * a - 0.2145988016f;
    p = p * a + 1.5707963050f;
    lanes r = sqrt(1.0f - a) * p;
    return select(r, PI_F - r, c < 0.0f);
}

/* NDF mass per unit x = ln tan(theta): du/dx at tan^2(theta) = t2. */
inline lanes ndf_weight(int ndf, float a2, lanes t2)
{
    if (ndf == NDF_GGX) {
        lanes s = a2 + t2;
        return 2.0f * a2 * t2 / (s * s);
    }
    lanes w = t2 / a2;
    return 2.0f * w * exp(-w);
}

/* Smith Lambda for the Beckmann NDF at cos theta = c (exact erf form). */
inline lanes lambda_beckmann(float alpha, lanes c)
{
    lanes a = c / (alpha * sqrt(fmax(1.0f - c * c, 1e-30f)));
    return 0.5f * (exp(-a * a) / (a * 1.7724539f) - erfc(a));
}

typedef struct {
    int ndf, geometry;
    float mu, alpha, a2, sv;
    float sv_ggx;   /* sqrt(mu^2 + a2 (1 - mu^2)) for GGX's correlated term */
    float lam_v;    /* Beckmann Lambda(v) */
    float g1v_k;    /* Schlick: mu (1 - k) + k */
    float k;
} texel_t;

/* G vh / (mu nh) for half vectors (cos, sin theta) = (ch, sh) at cos(phi) = cp; zero where the
 * mirror direction is below the horizon. Also returns v.h. */
inline lanes weight_f(const texel_t *t, lanes ch, lanes sh, lanes cp, lanes *vh_out)
{
    lanes vh = t->sv * sh * cp + t->mu * ch;
    lanes nl_raw = 2.0f * vh * ch - t->mu;
    lanes nl = fmax(nl_raw, 1e-30f);
    *vh_out = vh;
    lanes f;
    if (t->geometry == GEOMETRY_CORRELATED) {
        if (t->ndf == NDF_GGX) {
            /* G2 = 2 nl mu / (nl S(v) + mu S(l)),  S(c) = sqrt(c^2 + a2 (1 - c^2)); mu cancels. */
            lanes sl = sqrt(nl * nl + t->a2 * (1.0f - nl * nl));
            f = 2.0f * nl * vh / (ch * (nl * t->sv_ggx + t->mu * sl));
        } else {
            lanes g = 1.0f / (1.0f + t->lam_v + lambda_beckmann(t->alpha, nl));
            f = g * vh / (t->mu * ch);
        }
    } else {
        /* Schlick-GGX, k = alpha / 2: G = G1(v) G1(l), G1(c) = c / (c (1 - k) + k); mu cancels. */
        f = nl * vh / (ch * t->g1v_k * (nl * (1.0f - t->k) + t->k));
    }
    return select((lanes)(0.0f), f, nl_raw > 0.0f);
}

inline float lane_sum(lanes v)
{
    float4 h = v.lo + v.hi;
    return (h.s0 + h.s1) + (h.s2 + h.s3);
}

/* One texel per work item; rows row0 .. row0 + global_size(1) - 1. theta_nodes / theta_weights hold
 * a Gauss–Legendre rule on [0, 1] padded with zero weights to a multiple of 8 (theta_chunks x 8);
 * phi_rule the positive half of a rule on [-1, 1] (the integrand is even in phi).
 * Output (A, B), or (B, A + B) with multiscatter. */
__kernel void brdf_lut(int n, int row0, int ndf, int geometry, int multiscatter,
                       int theta_chunks, __global const float *theta_nodes, __global const float *theta_weights,
                       int n_phi, __global const float2 *phi_rule,
                       float panel_width, __global float2 *out)
{
    int i = get_global_id(0), j = row0 + get_global_id(1);
    texel_t t;
    t.ndf = ndf;
    t.geometry = geometry;
    t.mu = ((float)i + 0.5f) / (float)n;
    float r = ((float)j + 0.5f) / (float)n;
    t.alpha = r * r;
    t.a2 = t.alpha * t.alpha;
    t.sv = sqrt((1.0f - t.mu) * (1.0f + t.mu));
    t.sv_ggx = sqrt(t.mu * t.mu + t.a2 * t.sv * t.sv);
    t.lam_v = (ndf == NDF_GGX) ? 0.0f : lambda_beckmann(t.alpha, (lanes)(t.mu)).s0;
    t.k = 0.5f * t.alpha;
    t.g1v_k = t.mu * (1.0f - t.k) + t.k;

    float mu = t.mu;
    float x1 = log(mu / (1.0f + t.sv));          /* ln tan(theta1) */
    float x2 = -x1;                               /* ln tan(theta2) */
    float la = log(t.alpha);
    float xa = la - 5.0f;
    float xb = (ndf == NDF_GGX) ? x2 : fmin(x2, la + 1.5f);

    /* theta -> 0 mass below xa, at the integrand's limit G(v, v) with vh = mu. */
    float u0 = (ndf == NDF_GGX) ? 4.5397868e-05f : 4.5398899e-05f;
    lanes vh0;
    float f0 = weight_f(&t, (lanes)(1.0f), (lanes)(0.0f), (lanes)(1.0f), &vh0).s0;
    float fc0 = (1.0f - mu) * (1.0f - mu);
    fc0 = fc0 * fc0 * (1.0f - mu);
    float tail_a = u0 * f0 * (1.0f - fc0), tail_b = u0 * f0 * fc0;

    /* Breakpoints inside [xa, xb], sorted. */
    float cand[MAX_BREAKS] = {xa, x1, la - 1.0f, la + 1.0f, xb};
    float br[MAX_BREAKS];
    int nb = 0;
    for (int c = 0; c < MAX_BREAKS; ++c) {
        float p = cand[c];
        if (p < xa || p > xb)
            continue;
        int at = nb++;
        while (at > 0 && br[at - 1] > p) {
            br[at] = br[at - 1];
            --at;
        }
        br[at] = p;
    }

    lanes sum_a = 0.0f, sum_b = 0.0f;
    for (int b = 0; b + 1 < nb; ++b) {
        float lo = br[b], hi = br[b + 1];
        if (hi - lo < 1e-6f)
            continue;
        int panels = max(1, (int)ceil((hi - lo) / panel_width));
        float width = (hi - lo) / (float)panels;
        int full_phi = hi <= x1;                  /* below theta1 the whole lobe is above the horizon */
        for (int p = 0; p < panels; ++p) {
            float e0 = lo + width * (float)p;
            int left = (p == 0) && (lo == x1);    /* square-root ends of phimax */
            int right = (p == panels - 1) && (hi == x1 || hi == x2);
            for (int c = 0; c < theta_chunks; ++c) {
                lanes s = vload8(c, theta_nodes);
                lanes ds = vload8(c, theta_weights) * width;
                if (left && right) {
                    ds *= 6.0f * s * (1.0f - s);
                    s = s * s * (3.0f - 2.0f * s);
                } else if (left) {
                    ds *= 2.0f * s;
                    s = s * s;
                } else if (right) {
                    ds *= 2.0f * (1.0f - s);
                    s = 1.0f - (1.0f - s) * (1.0f - s);
                }
                lanes tan_h = exp(e0 + width * s);
                lanes t2 = tan_h * tan_h;
                lanes ch = rsqrt(1.0f + t2);
                lanes sh = tan_h * ch;
                lanes phimax = PI_F;
                if (!full_phi)
                    phimax = acos_poly(clamp(mu * (t2 - 1.0f) / (2.0f * tan_h * t.sv), -1.0f, 1.0f));
                lanes wq = ds * ndf_weight(ndf, t.a2, t2) * phimax * (1.0f / PI_F);
                lanes acc_a = 0.0f, acc_b = 0.0f;
                for (int m = 0; m < n_phi; ++m) {
                    float2 pn = phi_rule[m];
                    lanes vh;
                    lanes f = weight_f(&t, ch, sh, cos_0_pi(phimax * pn.x), &vh);
                    lanes om = 1.0f - vh;
                    lanes fc = om * om;
                    fc = fc * fc * om;
                    acc_a += pn.y * f * (1.0f - fc);
                    acc_b += pn.y * f * fc;
                }
                sum_a += wq * acc_a;
                sum_b += wq * acc_b;
            }
        }
    }
    float a = tail_a + lane_sum(sum_a), bias = tail_b + lane_sum(sum_b);
    out[j * n + i] = multiscatter ? (float2)(bias, a + bias) : (float2)(a, bias);
}
