/* formats.cl — texel encoders that numpy is slow at (host side: envbake/formats.py). */

#include "common.h"

/* float32 -> IEEE 754 binary16 as a file stores it (common.h store_half4); four values per work-item. */
__kernel void float_to_half(__global const float4 *src, __global half *dst)
{
    size_t i = get_global_id(0);
    store_half4(src[i], i, dst);
}
