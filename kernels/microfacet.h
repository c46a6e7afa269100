/* microfacet.h — the normal distribution functions, shared by the prefilter, preview and lut kernels. */
#ifndef ENVBAKE_MICROFACET_H
#define ENVBAKE_MICROFACET_H

#define NDF_GGX 0
#define NDF_BECKMANN 1

/* D(h) at n.h = nh for alpha^2 = a2 (alpha = roughness^2):
 * GGX a2 / (pi ((n.h)^2 (a2 - 1) + 1)^2); Beckmann exp(-tan^2(theta_h) / a2) / (pi a2 cos^4(theta_h)). */
inline float ndf_eval_cos2(int ndf, float a2, float c2)  /* c2 = (n.h)^2 */
{
    if (ndf == NDF_GGX) {
        float d = c2 * (a2 - 1.0f) + 1.0f;
        return a2 / (PI_F * d * d);
    }
    float t2 = (1.0f - c2) / c2;
    return exp(-t2 / a2) / (PI_F * a2 * c2 * c2);
}

inline float ndf_eval(int ndf, float a2, float nh)
{
    return ndf_eval_cos2(ndf, a2, nh * nh);
}

#endif
