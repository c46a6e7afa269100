/* formats.cl — texel encoders that numpy is slow at (host side: envbake/formats.py). */

/* float32 -> IEEE 754 binary16, round to nearest even (what numpy's astype(float16) does), four
 * values per work-item. vstore_half is core OpenCL C: no cl_khr_fp16 needed. */
__kernel void float_to_half(__global const float4 *src, __global half *dst)
{
    size_t i = get_global_id(0);
    vstore_half4_rte(src[i], i, dst);
}
