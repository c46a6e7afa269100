/* formats.cl — texel encoders that numpy is slow at (host side: envbake/formats.py). */

#define HALF_MAX 65504.0f

/* float32 -> IEEE 754 binary16, round to nearest even (what numpy's astype(float16) does), with
 * NaN -> 0 and everything clamped to +-HALF_MAX first (a file never gets an Inf); four values per
 * work-item. vstore_half is core OpenCL C: no cl_khr_fp16 needed. */
__kernel void float_to_half(__global const float4 *src, __global half *dst)
{
    size_t i = get_global_id(0);
    float4 v = src[i];
    v = isnan(v) ? (float4)(0.0f) : v;
    v = v < -HALF_MAX ? (float4)(-HALF_MAX) : (v > HALF_MAX ? (float4)(HALF_MAX) : v);
    vstore_half4_rte(v, i, dst);
}
