/* bvh.cl — the linear BVH of envbake/bvh.py: Morton codes of the triangles, the binary radix tree
 * over them (Karras 2012), and the bounds and winding-number data of the 8-wide tree's lanes.
 * The host sorts the codes (numpy) and collapses the binary tree to 8 wide.
 *
 * Triangles are read through their corner indices: vertices are float4 (xyz used), faces three ints.
 */

#include "layouts.h"

/* 21 bits of v spread to every third bit of a 64-bit word. */
inline ulong spread3(ulong v)
{
    v &= 0x1fffffUL;
    v = (v | (v << 32)) & 0x1f00000000ffffUL;
    v = (v | (v << 16)) & 0x1f0000ff0000ffUL;
    v = (v | (v << 8)) & 0x100f00f00f00f00fUL;
    v = (v | (v << 4)) & 0x10c30c30c30c30c3UL;
    v = (v | (v << 2)) & 0x1249249249249249UL;
    return v;
}

/* Sort key of each triangle: the Morton code of its centroid on a 2^21 lattice over [lo, lo + 1/scale],
 * shifted up to leave `index_bits` low bits for the triangle's own index, so that every key is
 * distinct (the radix tree needs distinct keys; the sort is then the same whatever its stability). */
__kernel void bvh_morton(__global const float4 *vertices, __global const int *faces, int count,
                         float4 lo, float4 scale, int index_bits, __global ulong *keys)
{
    int t = get_global_id(0);
    if (t >= count) return;
    float3 c = (vertices[faces[3 * t]].xyz + vertices[faces[3 * t + 1]].xyz + vertices[faces[3 * t + 2]].xyz)
               * (1.0f / 3.0f);
    float3 q = (c - lo.xyz) * scale.xyz * 2097151.0f;
    q = q < 0.0f ? (float3)(0.0f) : (q > 2097151.0f ? (float3)(2097151.0f) : q);
    ulong m = (spread3((ulong)q.x) << 2) | (spread3((ulong)q.y) << 1) | spread3((ulong)q.z);
    keys[t] = ((m >> index_bits) << index_bits) | (ulong)t;
}

/* Length of the common prefix of sorted keys i and j; -1 outside the array. */
inline int common_prefix(__global const ulong *keys, int count, int i, int j)
{
    if (j < 0 || j >= count) return -1;
    return (int)clz(keys[i] ^ keys[j]);
}

/* Internal node i of the binary radix tree over `count` sorted distinct keys (Karras 2012, fig. 4):
 * the range of keys it covers and its two children. Children below count - 1 are internal nodes,
 * the others leaves: count - 1 + key index. */
__kernel void bvh_radix_tree(__global const ulong *keys, int count, __global int *first, __global int *last,
                             __global int *left, __global int *right)
{
    int i = get_global_id(0);
    if (i >= count - 1) return;
    int d = common_prefix(keys, count, i, i + 1) > common_prefix(keys, count, i, i - 1) ? 1 : -1;
    int shortest = common_prefix(keys, count, i, i - d);
    int reach = 2;  /* an upper bound on the range's length, then the length by binary search */
    while (common_prefix(keys, count, i, i + reach * d) > shortest) reach *= 2;
    int length = 0;
    for (int step = reach / 2; step >= 1; step /= 2)
        if (common_prefix(keys, count, i, i + (length + step) * d) > shortest) length += step;
    int j = i + length * d;
    int node_prefix = common_prefix(keys, count, i, j);
    int split = 0;  /* the last key sharing more than node_prefix bits with key i */
    for (int div = 2;; div *= 2) {
        int step = (length + div - 1) / div;
        if (common_prefix(keys, count, i, i + (split + step) * d) > node_prefix) split += step;
        if (step == 1) break;
    }
    int gamma = i + split * d + min(d, 0);
    int lo = min(i, j), hi = max(i, j);
    first[i] = lo;
    last[i] = hi;
    left[i] = lo == gamma ? count - 1 + gamma : gamma;
    right[i] = hi == gamma + 1 ? count - 1 + gamma + 1 : gamma + 1;
}

inline float3 min3v(float3 a, float3 b) { return a < b ? a : b; }
inline float3 max3v(float3 a, float3 b) { return a > b ? a : b; }

/* The record of one lane of the 8-wide tree, the sorted triangles first[l] .. first[l] + count[l] - 1,
 * written to lane slot[l] % LANES of wide node slot[l] / LANES (rows: kernels/layouts.h): box min and max,
 * and where the lane holds at most `oriented_max` triangles, a flat box oriented to their mean plane:
 * axis n = the unit area vector, u = the in-plane direction to the corner farthest from the
 * area-weighted centroid, v = n x u; its centre and half extents along n, u, v (half extent along n
 * -1: none); with winding data, the expansion record: centre, radius, area vector, trace of M and M's
 * first 8 entries, M = sum_t a_t (c_t - centre)^T = S - A centre^T with the first moment
 * S = sum_t a_t c_t^T (Barill et al. 2018). The radius is the farthest corner's distance where the
 * lane gets an oriented box (passes over its triangles), else the farthest box corner's: larger, so
 * the expansion's error bound holds either way. `slack` widens the oriented box and the radius for
 * float32 rounding. Each lane sums its own triangles in a fixed order: no atomics, the same bits
 * every run. */
__kernel void bvh_lanes(__global const float4 *vertices, __global const int *faces, __global const int *first,
                        __global const int *count, __global const int *slot, __global const int *ref,
                        int oriented_max, int lanes, float slack, int winding,
                        __global float *wide, __global float *expand)
{
    int l = get_global_id(0);
    if (l >= lanes) return;
    int start = first[l], end = first[l] + count[l];
    float3 lo = (float3)(INFINITY), hi = (float3)(-INFINITY), area_vec = (float3)(0.0f), weighted = (float3)(0.0f);
    float3 sx = (float3)(0.0f), sy = (float3)(0.0f), sz = (float3)(0.0f);  /* rows of S */
    float area = 0.0f;
    for (int t = start; t < end; ++t) {
        float3 a = vertices[faces[3 * t]].xyz, b = vertices[faces[3 * t + 1]].xyz, c = vertices[faces[3 * t + 2]].xyz;
        lo = min3v(lo, min3v(a, min3v(b, c)));
        hi = max3v(hi, max3v(a, max3v(b, c)));
        float3 n = 0.5f * cross(b - a, c - a);
        float s = sqrt(dot(n, n));
        float3 g = (a + b + c) * (1.0f / 3.0f);
        area_vec += n;
        area += s;
        weighted += s * g;
        sx += n.x * g;
        sy += n.y * g;
        sz += n.z * g;
    }
    float3 centre = area > 0.0f ? weighted / area : 0.5f * (lo + hi);
    float len = sqrt(dot(area_vec, area_vec));
    float3 axis = len > 0.0f ? area_vec / len : (float3)(0.0f, 0.0f, 1.0f);
    bool oriented = count[l] <= oriented_max;
    float3 far = max3v(hi - centre, centre - lo);
    float radius2 = dot(far, far), lateral = 0.0f;
    float3 u = fabs(axis.x) < 0.9f ? (float3)(1.0f, 0.0f, 0.0f) : (float3)(0.0f, 1.0f, 0.0f);
    float3 e_lo = (float3)(INFINITY), e_hi = (float3)(-INFINITY);  /* along n, u, v */
    if (oriented) {
        radius2 = 0.0f;
        float3 across = (float3)(0.0f);
        for (int t = start; t < end; ++t) {
            for (int k = 0; k < 3; ++k) {
                float3 o = vertices[faces[3 * t + k]].xyz - centre;
                float3 q = o - dot(o, axis) * axis;
                radius2 = fmax(radius2, dot(o, o));
                if (dot(q, q) > lateral) { lateral = dot(q, q); across = q; }
            }
        }
        u = lateral > 0.0f ? across : u - dot(u, axis) * axis;  /* else any in-plane direction */
        u = normalize(u);
        float3 v = cross(axis, u);
        for (int t = start; t < end; ++t) {
            for (int k = 0; k < 3; ++k) {
                float3 o = vertices[faces[3 * t + k]].xyz - centre;
                float3 x = (float3)(dot(o, axis), dot(o, u), dot(o, v));
                e_lo = min3v(e_lo, x);
                e_hi = max3v(e_hi, x);
            }
        }
    }
    float radius = sqrt(radius2);
    float extra = slack + 1e-6f * radius;  /* rounding of the offsets and the axes */
    int node = slot[l] / LANES, lane = slot[l] % LANES;
    __global float *w = wide + (node * WIDE_RECORD) * LANES + lane;  /* row r of the lane: w[LANES * r] */
    float record[WIDE_RECORD] = {0.0f};
    record[WIDE_LO_X] = lo.x; record[WIDE_LO_Y] = lo.y; record[WIDE_LO_Z] = lo.z;
    record[WIDE_HI_X] = hi.x; record[WIDE_HI_Y] = hi.y; record[WIDE_HI_Z] = hi.z;
    record[WIDE_REACH_N] = -1.0f;  /* no oriented box */
    record[WIDE_REF] = as_float(ref[l]);
    if (oriented) {
        float3 mid = 0.5f * (e_lo + e_hi), reach = 0.5f * (e_hi - e_lo) + extra;
        float3 c = centre + mid.x * axis + mid.y * u + mid.z * cross(axis, u);
        record[WIDE_CENTRE_X] = c.x; record[WIDE_CENTRE_Y] = c.y; record[WIDE_CENTRE_Z] = c.z;
        record[WIDE_N_X] = axis.x; record[WIDE_N_Y] = axis.y; record[WIDE_N_Z] = axis.z;
        record[WIDE_REACH_N] = reach.x; record[WIDE_REACH_U] = reach.y; record[WIDE_REACH_V] = reach.z;
        record[WIDE_U_X] = u.x; record[WIDE_U_Y] = u.y; record[WIDE_U_Z] = u.z;
    }
    for (int k = 0; k < WIDE_RECORD; ++k) w[LANES * k] = record[k];
    if (!winding) return;
    float3 mx = sx - area_vec.x * centre, my = sy - area_vec.y * centre, mz = sz - area_vec.z * centre;
    __global float *e = expand + (node * EXPANSION_RECORD) * LANES + lane;
    float data[EXPANSION_RECORD] = {0.0f};
    data[EXPANSION_CENTRE_X] = centre.x; data[EXPANSION_CENTRE_Y] = centre.y; data[EXPANSION_CENTRE_Z] = centre.z;
    data[EXPANSION_RADIUS] = radius + extra;
    data[EXPANSION_AREA_X] = area_vec.x; data[EXPANSION_AREA_Y] = area_vec.y; data[EXPANSION_AREA_Z] = area_vec.z;
    data[EXPANSION_TRACE] = mx.x + my.y + mz.z;
    data[EXPANSION_M_XX] = mx.x; data[EXPANSION_M_XY] = mx.y; data[EXPANSION_M_XZ] = mx.z;
    data[EXPANSION_M_YX] = my.x; data[EXPANSION_M_YY] = my.y; data[EXPANSION_M_YZ] = my.z;
    data[EXPANSION_M_ZX] = mz.x; data[EXPANSION_M_ZY] = mz.y;
    for (int k = 0; k < EXPANSION_RECORD; ++k) e[LANES * k] = data[k];
}
