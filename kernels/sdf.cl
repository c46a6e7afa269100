/* sdf.cl — mesh signed distance volume: exact closest-triangle distance, fast winding number sign,
 * ray-parity sign. Host side: envbake/sdf.py; the BVH it reads: envbake/bvh.py.
 *
 * Distance and winding number read the 8-wide tree: WIDE_RECORD float8 rows per wide node, lane k
 * describing child k, so one float8 operation tests all eight children; a leaf's (at most 8)
 * triangles are one packet of PACKET_RECORD rows, and expand holds EXPANSION_RECORD rows of
 * winding-number data per wide node (rows named in kernels/layouts.h, generated from
 * envbake/layouts.py). Child references (row WIDE_REF): a wide node index, ~packet, or 0 for an
 * empty lane. On a CPU the float8 arithmetic is SIMD; the traversal around it is scalar per work-item.
 * The parity sign reads a complete binary tree in heap order (node n has children 2n+1, 2n+2); all
 * leaves sit at one depth, leaf L = node (leaf_base + L) holds triangles leaf_start[L] ..
 * leaf_start[L+1]-1. Triangles are three float4 corners each (xyz used), sorted into leaf order;
 * box[2n], box[2n+1] are node n's box.
 *
 * Voxels are visited brick by brick, a work-item per 2^3 sub-brick whose eight voxels walk the tree
 * together (nearest_dist2_points); bricks likewise in groups of 2^3, and the winding numbers' lattice
 * points in blocks of 2^3. Results are written x-fastest over the grid.
 */

#include "common.h"
#include "layouts.h"

#define BRICK 4
#define BRICK_VOXELS (BRICK * BRICK * BRICK)
#define STACK 96  /* tree walks' stacks: 1 + 7 per wide level, so 13 levels (envbake/bvh.py WIDE_LEVELS) */
#define WIDTH LANES  /* children per wide node, triangles per packet */
#define CANDIDATES 16  /* leaves listed per brick, at most: envbake/sdf.py */
#define LIST_LEAF_VOXELS 5.0f  /* bricks list candidates only where the nearest leaf is this many voxels across */
#define SUB 2          /* a voxel work-item: a SUB^3 sub-brick of a brick */
#define SUB_VOXELS (SUB * SUB * SUB)
#define SUBS_PER_BRICK (BRICK_VOXELS / SUB_VOXELS)
#define GROUP 8        /* bricks a work-item of sdf_brick_distance walks for together (2^3) */
#define INV_4PI 0.0795774715459476678f

/* PoCL calls clamp, fmin, fmax, fabs, select, any, atan2 and vstore8 out of line: the hot paths
 * below use these plain-arithmetic forms (vector ?: selects per lane; abs8, atan2_8 in common.h). */
inline float8 min8v(float8 a, float8 b) { return a < b ? a : b; }
inline float8 max8v(float8 a, float8 b) { return a > b ? a : b; }
inline float8 clamp01_8(float8 x) { return x < 0.0f ? (float8)(0.0f) : (x > 1.0f ? (float8)(1.0f) : x); }
inline void store8f(float8 v, float *out)
{
    out[0] = v.s0; out[1] = v.s1; out[2] = v.s2; out[3] = v.s3;
    out[4] = v.s4; out[5] = v.s5; out[6] = v.s6; out[7] = v.s7;
}

inline void store8i(int8 v, int *out)
{
    out[0] = v.s0; out[1] = v.s1; out[2] = v.s2; out[3] = v.s3;
    out[4] = v.s4; out[5] = v.s5; out[6] = v.s6; out[7] = v.s7;
}

/* Fold the edge point e (p's offset from it) into the nearest so far: its squared distance and
 * offset c. The distance takes the lane-wise minimum, the offset changes only where e is strictly
 * nearer (a tie keeps the earlier edge's). */
inline void nearer_edge(float8 ex, float8 ey, float8 ez, float8 *edge, float8 *cx, float8 *cy, float8 *cz)
{
    float8 e2 = ex * ex + ey * ey + ez * ez;
    int8 nearer = e2 < *edge;
    *edge = min8v(*edge, e2);
    *cx = nearer ? ex : *cx;
    *cy = nearer ? ey : *cy;
    *cz = nearer ? ez : *cz;
}

/* Squared distances from p to the 8 triangles of a leaf packet k, and the offsets p - q to each
 * lane's closest point q, without branches so the float8 operations run as SIMD on a CPU: the plane
 * distance where p's foot lies inside the triangle, else the nearest of the three edge segments. */
inline float8 packet_offset(float3 p, __global const float8 *k, float8 *ox, float8 *oy, float8 *oz)
{
    float8 px = (float8)(p.x) - k[PACKET_A_X], py = (float8)(p.y) - k[PACKET_A_Y];
    float8 pz = (float8)(p.z) - k[PACKET_A_Z];
    float8 h = px * k[PACKET_N_X] + py * k[PACKET_N_Y] + pz * k[PACKET_N_Z];
    float8 s_ab = px * k[PACKET_M_AB_X] + py * k[PACKET_M_AB_Y] + pz * k[PACKET_M_AB_Z];
    float8 s_bc = px * k[PACKET_M_BC_X] + py * k[PACKET_M_BC_Y] + pz * k[PACKET_M_BC_Z];
    float8 s_ca = px * k[PACKET_M_CA_X] + py * k[PACKET_M_CA_Y] + pz * k[PACKET_M_CA_Z];
    int8 inside = (s_ab >= 0.0f) & (s_bc >= k[PACKET_OFFSET_BC]) & (s_ca >= k[PACKET_OFFSET_CA]);
    float8 t = clamp01_8((px * k[PACKET_AB_X] + py * k[PACKET_AB_Y] + pz * k[PACKET_AB_Z]) * k[PACKET_INV_AB2]);
    float8 cx = px - t * k[PACKET_AB_X], cy = py - t * k[PACKET_AB_Y], cz = pz - t * k[PACKET_AB_Z];
    float8 edge = cx * cx + cy * cy + cz * cz;
    t = clamp01_8((px * k[PACKET_AC_X] + py * k[PACKET_AC_Y] + pz * k[PACKET_AC_Z]) * k[PACKET_INV_AC2]);
    nearer_edge(px - t * k[PACKET_AC_X], py - t * k[PACKET_AC_Y], pz - t * k[PACKET_AC_Z], &edge, &cx, &cy, &cz);
    float8 bx = px - k[PACKET_AB_X], by = py - k[PACKET_AB_Y], bz = pz - k[PACKET_AB_Z];  /* from b */
    t = clamp01_8((bx * k[PACKET_BC_X] + by * k[PACKET_BC_Y] + bz * k[PACKET_BC_Z]) * k[PACKET_INV_BC2]);
    nearer_edge(bx - t * k[PACKET_BC_X], by - t * k[PACKET_BC_Y], bz - t * k[PACKET_BC_Z], &edge, &cx, &cy, &cz);
    *ox = inside ? h * k[PACKET_N_X] : cx;
    *oy = inside ? h * k[PACKET_N_Y] : cy;
    *oz = inside ? h * k[PACKET_N_Z] : cz;
    return inside ? h * h : edge;
}

/* packet_offset's distances alone (inlined, the offsets' selects drop out). */
inline float8 packet_dist2(float3 p, __global const float8 *k)
{
    float8 ox, oy, oz;
    return packet_offset(p, k, &ox, &oy, &oz);
}

inline float min8(float8 v)
{
    float4 m = v.lo < v.hi ? v.lo : v.hi;
    float2 n = m.lo < m.hi ? m.lo : m.hi;
    return n.x < n.y ? n.x : n.y;
}

/* Squared lower bounds on the distance from p to anything inside each child of wide node w: the
 * larger of the distances to its box and to its box oriented to the mean plane (axes n, u and
 * v = n x u: tight across a nearly planar patch, and along it). Empty lanes have an inverted box:
 * +inf. Lanes come in ascending size, so where lane 0 has no oriented box no lane has one. */
inline float8 child_dist2(float3 p, __global const float8 *w)
{
    float8 px = (float8)(p.x), py = (float8)(p.y), pz = (float8)(p.z);
    float8 dx = max8v(max8v(w[WIDE_LO_X] - px, px - w[WIDE_HI_X]), (float8)(0.0f));
    float8 dy = max8v(max8v(w[WIDE_LO_Y] - py, py - w[WIDE_HI_Y]), (float8)(0.0f));
    float8 dz = max8v(max8v(w[WIDE_LO_Z] - pz, pz - w[WIDE_HI_Z]), (float8)(0.0f));
    float8 to_box = dx * dx + dy * dy + dz * dz;
    if (w[WIDE_REACH_N].s0 < 0.0f)  /* children too large for an oriented box (lane 0 is never empty) */
        return to_box;
    float8 qx = px - w[WIDE_CENTRE_X], qy = py - w[WIDE_CENTRE_Y], qz = pz - w[WIDE_CENTRE_Z];
    float8 vx = w[WIDE_N_Y] * w[WIDE_U_Z] - w[WIDE_N_Z] * w[WIDE_U_Y];
    float8 vy = w[WIDE_N_Z] * w[WIDE_U_X] - w[WIDE_N_X] * w[WIDE_U_Z];
    float8 vz = w[WIDE_N_X] * w[WIDE_U_Y] - w[WIDE_N_Y] * w[WIDE_U_X];
    float8 hn = max8v(abs8(qx * w[WIDE_N_X] + qy * w[WIDE_N_Y] + qz * w[WIDE_N_Z]) - w[WIDE_REACH_N], (float8)(0.0f));
    float8 hu = max8v(abs8(qx * w[WIDE_U_X] + qy * w[WIDE_U_Y] + qz * w[WIDE_U_Z]) - w[WIDE_REACH_U], (float8)(0.0f));
    float8 hv = max8v(abs8(qx * vx + qy * vy + qz * vz) - w[WIDE_REACH_V], (float8)(0.0f));
    return w[WIDE_REACH_N] >= 0.0f ? max8v(to_box, hn * hn + hu * hu + hv * hv) : to_box;
}

/* The index of the lowest set bit of mask (> 0): the next point of a mask (OpenCL 1.2 has no ctz). */
inline int lowest_bit(int mask) { return popcount((mask & -mask) - 1); }

/* Push `node` (lower bound `bound`, point mask `mask`) onto the run stack[base .. sp) of one node's
 * children, kept sorted by insertion: the smallest bound on top, popped first. */
inline void push_sorted(int *stack, int *stack_m, float *stack_d, int base, int *sp, int node, int mask,
                        float bound)
{
    int i = (*sp)++;
    for (; i > base && stack_d[i - 1] < bound; --i) {
        stack[i] = stack[i - 1];
        stack_m[i] = stack_m[i - 1];
        stack_d[i] = stack_d[i - 1];
    }
    stack[i] = node;
    stack_m[i] = mask;
    stack_d[i] = bound;
}

/* The squared distances from the points p[i] of `points` (a bit mask; at most 8 points: a sub-brick's
 * voxels or a group's brick centres) to the mesh, each searching only below its best[i] (an upper
 * bound, or INFINITY; tightened in place); nearest[i] = the leaf that holds it, where one is found
 * below the starting best[i]. The points walk the tree together, each stack entry carrying the mask
 * of the points whose bound the node was below when pushed: a point tests every node and leaf its
 * own search would, so it finds the same nearest triangle, while the stack, the node loads and the
 * branches are shared. `ordered` (searches from INFINITY): children are pushed nearest on top
 * (their least bound over the points), so the bounds tighten early. Else (near-exact bounds, which
 * visit nearly the same nodes in any order) they are pushed as they come, without branches. */
inline void nearest_dist2_points(const float3 *p, int points, float *best, int *nearest, bool ordered,
                                 __global const float8 *wide, __global const float8 *packets)
{
    int stack[STACK], stack_m[STACK];
    float stack_d[STACK];
    int sp = 0;
    stack[sp] = 0;
    stack_m[sp] = points;
    stack_d[sp++] = 0.0f;
    while (sp > 0) {
        --sp;
        int node = stack[sp], mask = stack_m[sp];
        if (ordered) {
            float worst = 0.0f;
            for (int m = mask; m; m &= m - 1) worst = fmax(worst, best[lowest_bit(m)]);
            if (stack_d[sp] >= worst) continue;  /* no point of the entry can find anything nearer there */
        }
        if (node < 0) {
            __global const float8 *k = packets + PACKET_RECORD * ~node;
            for (; mask; mask &= mask - 1) {
                int i = lowest_bit(mask);
                float d2 = min8(packet_dist2(p[i], k));
                bool nearer = d2 < best[i];  /* selects, not a branch: a CPU mispredicts it */
                if (ordered) nearest[i] = nearer ? ~node : nearest[i];
                best[i] = nearer ? d2 : best[i];
            }
            continue;
        }
        __global const float8 *w = wide + WIDE_RECORD * node;
        int8 open = (int8)(0);
        float8 lower = (float8)(INFINITY);
        for (; mask; mask &= mask - 1) {
            int i = lowest_bit(mask);
            float8 lb = child_dist2(p[i], w);
            open |= (lb < best[i]) & (int8)(1 << i);
            if (ordered) lower = min8v(lower, lb);
        }
        float lb[WIDTH];
        int child[WIDTH], entered[WIDTH];
        store8f(lower, lb);
        store8i(as_int8(w[WIDE_REF]), child);
        store8i(open, entered);
        int base = sp;
        for (int c = 0; c < WIDTH; ++c) {
            if (ordered) {
                if (entered[c]) push_sorted(stack, stack_m, stack_d, base, &sp, child[c], entered[c], lb[c]);
            } else {
                stack[sp] = child[c];
                stack_m[sp] = entered[c];
                sp += entered[c] != 0;
            }
        }
    }
}

inline float3 voxel_centre(int4 v, float4 origin, float h)
{
    return origin.xyz + ((float3)((float)v.x, (float)v.y, (float)v.z) + 0.5f) * h;
}

/* Unit offsets (gradients of the distance) from a packet's triangles to p; 0 where p touches one. */
inline void unit8(float8 d2, float8 *ox, float8 *oy, float8 *oz)
{
    float8 inv = d2 > 0.0f ? rsqrt(d2) : (float8)(0.0f);
    *ox *= inv; *oy *= inv; *oz *= inv;
}

/* For each brick i of a group (bit i of `walk`): the leaf packets that can hold the nearest triangle
 * of a voxel within `spread` of its centre p = p[i] (per axis at most e), into its list
 * (list + CANDIDATES * slot[i]), and how many into n[i], or -1 where more than CANDIDATES.
 * d = the distance from p to the mesh, reached at `leaf`. A voxel v has d(v) <= d + |v - p|, so its
 * nearest triangle lies within d + 2 spread of p: those leaves (ancestors pruned by their bounds)
 * are the first cut. Away from the surface (d > 2 spread) a second: distance to a triangle is
 * convex, with curvature at most 1 / distance, so with g = its gradient at p,
 *   d(v, t) >= d(p, t) + g_t . (v - p)   and   d(v, near) <= d + g_near . (v - p) + spread^2 / (2 (d - spread))
 * for the nearest triangle `near`; a triangle t with d(p, t) - d > sum |g_t - g_near| e + spread^2 /
 * (2 (d - spread)) is farther than `near` from every voxel. That leaves one or a few leaves where a
 * shell of width 2 spread around p would hold hundreds. `slack` covers float32 rounding.
 * The group's bricks walk the tree together, each stack entry with the mask of the bricks whose
 * reach it is in (the set each lists is the one its own walk would find, in another order). */
inline void nearest_candidates(const float3 *p, const float *d, const int *leaf, int walk, float spread,
                               float e, float slack, __global const float8 *wide,
                               __global const float8 *packets, __global int *list, const int *slot, int *n)
{
    float reach2[GROUP], curve[GROUP];
    float3 g_near[GROUP];
    for (int i = 0; i < GROUP; ++i) {
        float reach = d[i] + 2.0f * spread + slack;
        reach2[i] = reach * reach;
        n[i] = 0;
        g_near[i] = (float3)(0.0f);
        curve[i] = -1.0f;  /* < 0: near the surface, no tilt test */
        if (!(walk >> i & 1) || !(d[i] > 2.0f * spread)) continue;
        curve[i] = spread * spread / (2.0f * (d[i] - spread));
        float8 ox, oy, oz;
        float8 d2 = packet_offset(p[i], packets + PACKET_RECORD * leaf[i], &ox, &oy, &oz);
        unit8(d2, &ox, &oy, &oz);
        float m = min8(d2);
        float gx[WIDTH], gy[WIDTH], gz[WIDTH], dd[WIDTH];
        store8f(ox, gx); store8f(oy, gy); store8f(oz, gz); store8f(d2, dd);
        for (int c = 0; c < WIDTH; ++c)
            if (dd[c] == m) { g_near[i] = (float3)(gx[c], gy[c], gz[c]); break; }
    }
    int stack[STACK], stack_m[STACK];
    int sp = 0;
    stack[sp] = 0;
    stack_m[sp++] = walk;
    while (sp > 0) {
        --sp;
        int node = stack[sp], mask = stack_m[sp] & walk;  /* bricks whose list overflowed are done */
        if (node < 0) {
            __global const float8 *k = packets + PACKET_RECORD * ~node;
            for (; mask; mask &= mask - 1) {
                int i = lowest_bit(mask);
                float8 ox, oy, oz;
                float8 d2 = packet_offset(p[i], k, &ox, &oy, &oz);
                int8 near = d2 <= reach2[i];
                if (curve[i] >= 0.0f) {
                    unit8(d2, &ox, &oy, &oz);
                    float3 g = g_near[i];
                    float8 tilt = (abs8(ox - g.x) + abs8(oy - g.y) + abs8(oz - g.z)) * e;
                    near &= sqrt(d2) - d[i] <= tilt + curve[i] + slack;
                }
                if (!any(near)) continue;
                if (n[i] == CANDIDATES) { n[i] = -1; walk &= ~(1 << i); continue; }
                list[CANDIDATES * slot[i] + n[i]++] = ~node;
            }
            continue;
        }
        __global const float8 *w = wide + WIDE_RECORD * node;
        int8 open = (int8)(0);
        for (; mask; mask &= mask - 1) {
            int i = lowest_bit(mask);
            open |= (child_dist2(p[i], w) <= reach2[i]) & (int8)(1 << i);
        }
        int child[WIDTH], bricks[WIDTH];
        store8i(as_int8(w[WIDE_REF]), child);
        store8i(open, bricks);
        for (int c = 0; c < WIDTH; ++c) {
            if (!bricks[c]) continue;
            if (sp == STACK) {  /* a shell too wide to walk here: these bricks' voxels search the tree */
                for (int m = bricks[c] & walk; m; m &= m - 1) n[lowest_bit(m)] = -1;
                walk &= ~bricks[c];
                continue;
            }
            stack[sp] = child[c];
            stack_m[sp++] = bricks[c];
        }
    }
}

/* The largest extent along x, y or z of a leaf packet's triangles. */
inline float packet_extent(__global const float8 *k)
{
    float8 ax = k[PACKET_A_X], ay = k[PACKET_A_Y], az = k[PACKET_A_Z];
    float8 bx = ax + k[PACKET_AB_X], by = ay + k[PACKET_AB_Y], bz = az + k[PACKET_AB_Z];
    float8 cx = ax + k[PACKET_AC_X], cy = ay + k[PACKET_AC_Y], cz = az + k[PACKET_AC_Z];
    float8 lx = min8v(ax, min8v(bx, cx)), ly = min8v(ay, min8v(by, cy)), lz = min8v(az, min8v(bz, cz));
    float8 ux = max8v(ax, max8v(bx, cx)), uy = max8v(ay, max8v(by, cy)), uz = max8v(az, max8v(bz, cz));
    float ex = -min8(-ux) - min8(lx), ey = -min8(-uy) - min8(ly), ez = -min8(-uz) - min8(lz);
    return fmax(ex, fmax(ey, ez));
}

/* A group's bricks (bit i of `bricks_in`: centre p[i], results at slot[i]): the distance from each
 * centre, the leaf that holds it, and the leaves its voxels' nearest triangles can lie in
 * (nearest_candidates; count -1: too many, each voxel searches the tree). */
inline void brick_group(const float3 *p, const int *slot, int bricks_in, float h, __global const float8 *wide,
                        __global const float8 *packets, __global float *brick_dist, __global int *brick_leaf,
                        __global int *candidate_count, __global int *candidates)
{
    float d[GROUP];
    int leaf[GROUP], n[GROUP], walk = 0;
    float e = 0.5f * (BRICK - 1) * h;  /* voxel centres lie within e of p along each axis */
    for (int i = 0; i < GROUP; ++i) {
        d[i] = bricks_in >> i & 1 ? INFINITY : 0.0f;
        leaf[i] = 0;
    }
    nearest_dist2_points(p, bricks_in, d, leaf, true, wide, packets);
    for (int i = 0; i < GROUP; ++i) {
        if (slot[i] < 0) continue;
        d[i] = sqrt(d[i]);
        brick_dist[slot[i]] = d[i];
        brick_leaf[slot[i]] = leaf[i];
        /* Where leaves are small beside a brick, its list would overflow after a costly walk: its
         * voxels search the tree (which they then do faster than they would read a full list). */
        if (packet_extent(packets + PACKET_RECORD * leaf[i]) >= LIST_LEAF_VOXELS * h) walk |= 1 << i;
    }
    nearest_candidates(p, d, leaf, walk, 1.7320508f * e, e, 0.05f * h, wide, packets, candidates, slot, n);
    for (int i = 0; i < GROUP; ++i)
        if (slot[i] >= 0) candidate_count[slot[i]] = walk >> i & 1 ? n[i] : -1;
}

inline float3 brick_centre(int4 c, float4 origin, float h)
{
    return origin.xyz + (convert_float3(c.xyz) + 0.5f) * (BRICK * h);
}

/* Per group of 2^3 bricks of one tile (work-item g; bricks b = brick_offset + t, t counted over the
 * tile's bricks, x fastest): brick_group's results at slot t. */
__kernel void sdf_brick_distance(__global const float8 *wide, __global const float8 *packets,
                                 float4 origin, float h, int4 bricks, int brick_offset, int tile_bricks,
                                 __global float *brick_dist, __global int *brick_leaf,
                                 __global int *candidate_count, __global int *candidates)
{
    int layer = bricks.x * bricks.y, layers = tile_bricks / layer;
    int gx = (bricks.x + 1) / 2, gy = (bricks.y + 1) / 2, g = get_global_id(0);
    if (g >= gx * gy * ((layers + 1) / 2)) return;
    int4 first = (int4)(2 * (g % gx), 2 * ((g / gx) % gy), 2 * (g / (gx * gy)), 0);  /* tile-local */
    float3 p[GROUP];
    int slot[GROUP], bricks_in = 0;
    for (int i = 0; i < GROUP; ++i) {
        int4 c = first + (int4)(i % 2, (i / 2) % 2, i / 4, 0);
        slot[i] = -1;
        p[i] = (float3)(0.0f);
        if (c.x >= bricks.x || c.y >= bricks.y || c.z >= layers) continue;
        slot[i] = (c.z * bricks.y + c.y) * bricks.x + c.x;
        c.z += brick_offset / layer;
        p[i] = brick_centre(c, origin, h);
        bricks_in |= 1 << i;
    }
    brick_group(p, slot, bricks_in, h, wide, packets, brick_dist, brick_leaf, candidate_count, candidates);
}

/* sdf_brick_distance for listed groups (a sparse bake's): group g = groups[g] holds the bricks
 * (x, y, z) + (i % 2, i / 2 % 2, i / 4) of the grid for i < 4 w (w = its .w, 1 or 2 layers: the
 * groups the dense bake's tiles make), results at slot 8 g + i. */
__kernel void sdf_brick_groups(__global const float8 *wide, __global const float8 *packets,
                               float4 origin, float h, int4 bricks, __global const int4 *groups,
                               int group_offset, int count, __global float *brick_dist, __global int *brick_leaf,
                               __global int *candidate_count, __global int *candidates)
{
    int g = get_global_id(0) + group_offset;  /* launched in chunks */
    if (g >= count) return;
    int4 first = groups[g];
    float3 p[GROUP];
    int slot[GROUP], bricks_in = 0;
    for (int i = 0; i < GROUP; ++i) {
        int4 c = (int4)(first.x + i % 2, first.y + (i / 2) % 2, first.z + i / 4, 0);
        slot[i] = -1;
        p[i] = (float3)(0.0f);
        if (c.x >= bricks.x || c.y >= bricks.y || i / 4 >= first.w) continue;
        slot[i] = GROUP * g + i;
        p[i] = brick_centre(c, origin, h);
        bricks_in |= 1 << i;
    }
    brick_group(p, slot, bricks_in, h, wide, packets, brick_dist, brick_leaf, candidate_count, candidates);
}

/* The squared distances best[i] of a sub-brick's voxels p[i] to the mesh: where their brick listed its
 * n >= 0 candidate leaves (list), the nearest of them; else a search of the tree from the exact
 * distance to `leaf`, the leaf nearest the brick's centre: a true upper bound, and usually within a
 * hair of the answer. */
inline void sub_brick_dist2(const float3 *p, int n, __global const int *list, int leaf, float *best,
                            __global const float8 *wide, __global const float8 *packets)
{
    if (n >= 0) {
        float8 lanes[SUB_VOXELS];  /* per voxel, the nearest so far lane by lane: one min8 at the end */
        for (int i = 0; i < SUB_VOXELS; ++i) lanes[i] = (float8)(INFINITY);
        for (int k = 0; k < n; ++k) {
            __global const float8 *l = packets + PACKET_RECORD * list[k];
            for (int i = 0; i < SUB_VOXELS; ++i) lanes[i] = min8v(lanes[i], packet_dist2(p[i], l));
        }
        for (int i = 0; i < SUB_VOXELS; ++i) best[i] = min8(lanes[i]);
    } else {
        __global const float8 *l = packets + PACKET_RECORD * leaf;
        int nearest[SUB_VOXELS];
        for (int i = 0; i < SUB_VOXELS; ++i) best[i] = min8(packet_dist2(p[i], l));
        nearest_dist2_points(p, (1 << SUB_VOXELS) - 1, best, nearest, false, wide, packets);
    }
}

/* The centres of sub-brick s (0 .. 7) of brick b (grid coordinates) into p; in_grid[i]: whether
 * voxel i lies in the grid (voxels past its edge, in partial bricks, repeat the sub-brick's first).
 * Returns the sub-brick's first voxel. */
inline int4 sub_brick_points(int4 b, int s, int4 dims, float4 origin, float h, float3 *p, bool *in_grid)
{
    int4 corner = (int4)(b.x * BRICK + SUB * (s % 2), b.y * BRICK + SUB * ((s / 2) % 2), b.z * BRICK + SUB * (s / 4), 0);
    for (int i = 0; i < SUB_VOXELS; ++i) {
        int4 v = corner + (int4)(i % 2, (i / 2) % 2, i / 4, 0);
        bool inside = v.x < dims.x && v.y < dims.y && v.z < dims.z;
        v = inside ? v : corner;
        p[i] = voxel_centre(v, origin, h);
        in_grid[i] = inside;
    }
    return corner;
}

/* Unsigned distance of every voxel of a tile, a 2^3 sub-brick per work-item (item 0 = the first
 * sub-brick of brick brick_offset, the tile's first: brick_leaf and the candidate lists are the
 * tile's; dist holds the tile's z layers from z_offset), by sub_brick_dist2. */
__kernel void sdf_voxel_distance(__global const float8 *wide, __global const float8 *packets,
                                 float4 origin, float h, int4 dims, int4 bricks, int brick_offset,
                                 int item_offset, int tile_items, int z_offset, __global const int *brick_leaf,
                                 __global const int *candidate_count, __global const int *candidates,
                                 __global float *dist)
{
    int item = get_global_id(0) + item_offset;  /* launched in chunks of a tile */
    if (item >= tile_items) return;
    int t = item / SUBS_PER_BRICK, s = item % SUBS_PER_BRICK;
    int b = t + brick_offset;
    int4 brick = (int4)(b % bricks.x, (b / bricks.x) % bricks.y, b / (bricks.x * bricks.y), 0);
    float3 p[SUB_VOXELS];
    bool in_grid[SUB_VOXELS];
    int4 corner = sub_brick_points(brick, s, dims, origin, h, p, in_grid);
    if (corner.x >= dims.x || corner.y >= dims.y || corner.z >= dims.z) return;
    float best[SUB_VOXELS];
    sub_brick_dist2(p, candidate_count[t], candidates + CANDIDATES * t, brick_leaf[t], best, wide, packets);
    for (int i = 0; i < SUB_VOXELS; ++i) {
        int4 v = corner + (int4)(i % 2, (i / 2) % 2, i / 4, 0);
        if (in_grid[i]) dist[((v.z - z_offset) * dims.y + v.y) * dims.x + v.x] = sqrt(best[i]);
    }
}

/* sdf_voxel_distance for listed bricks (a sparse bake's): brick k = bricks[k] (grid coordinates x, y,
 * z; .w its slot in sdf_brick_groups' results), its 4^3 voxels at dist[64 k ..] (x fastest);
 * voxels past the grid's edge get -INFINITY. Work-item: sub-brick item % 8 of brick item / 8. */
__kernel void sdf_voxel_distance_list(__global const float8 *wide, __global const float8 *packets,
                                      float4 origin, float h, int4 dims, __global const int4 *bricks,
                                      int item_offset, int items, __global const int *brick_leaf,
                                      __global const int *candidate_count, __global const int *candidates,
                                      __global float *dist)
{
    int item = get_global_id(0) + item_offset;  /* launched in chunks */
    if (item >= items) return;
    int k = item / SUBS_PER_BRICK, s = item % SUBS_PER_BRICK;
    int4 b = bricks[k];
    int slot = b.w;
    float3 p[SUB_VOXELS];
    bool in_grid[SUB_VOXELS];
    int4 corner = sub_brick_points(b, s, dims, origin, h, p, in_grid);
    float best[SUB_VOXELS];
    for (int i = 0; i < SUB_VOXELS; ++i) best[i] = 0.0f;
    if (corner.x < dims.x && corner.y < dims.y && corner.z < dims.z)
        sub_brick_dist2(p, candidate_count[slot], candidates + CANDIDATES * slot, brick_leaf[slot], best, wide,
                        packets);
    for (int i = 0; i < SUB_VOXELS; ++i) {
        int4 v = corner - b * BRICK + (int4)(i % 2, (i / 2) % 2, i / 4, 0);
        dist[BRICK_VOXELS * k + (v.z * BRICK + v.y) * BRICK + v.x] = in_grid[i] ? sqrt(best[i]) : -INFINITY;
    }
}

/* Sum of the solid angles of a leaf packet's triangles seen from p (Van Oosterom & Strackee 1983);
 * repeated lanes weigh 0. */
inline float packet_solid_angle(float3 p, __global const float8 *k)
{
    float8 ax = k[PACKET_A_X] - (float8)(p.x), ay = k[PACKET_A_Y] - (float8)(p.y), az = k[PACKET_A_Z] - (float8)(p.z);
    float8 bx = ax + k[PACKET_AB_X], by = ay + k[PACKET_AB_Y], bz = az + k[PACKET_AB_Z];
    float8 cx = ax + k[PACKET_AC_X], cy = ay + k[PACKET_AC_Y], cz = az + k[PACKET_AC_Z];
    float8 la = sqrt(ax * ax + ay * ay + az * az), lb = sqrt(bx * bx + by * by + bz * bz);
    float8 lc = sqrt(cx * cx + cy * cy + cz * cz);
    float8 det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx);
    float8 div = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (ax * cx + ay * cy + az * cz) * lb
               + (bx * cx + by * cy + bz * cz) * la;
    float8 omega = 2.0f * atan2_8(det, div) * k[PACKET_REAL];
    float4 q = omega.lo + omega.hi;
    float2 r = q.lo + q.hi;
    return r.x + r.y;
}

/* The far-field part of a wide node's children at p (Barill et al. 2018): the sum of the expansions
 * e of the children whose expansion centre is farther than beta times their radius (*far: those
 * lanes). */
inline float far_field(float3 p, float beta2, __global const float8 *e, int8 ref, int8 *far)
{
    float8 rx = e[EXPANSION_CENTRE_X] - (float8)(p.x), ry = e[EXPANSION_CENTRE_Y] - (float8)(p.y);
    float8 rz = e[EXPANSION_CENTRE_Z] - (float8)(p.z);
    float8 d2 = rx * rx + ry * ry + rz * rz;
    *far = (d2 > beta2 * e[EXPANSION_RADIUS] * e[EXPANSION_RADIUS]) & (ref != 0);
    if (!any(*far)) return 0.0f;
    float8 inv2 = 1.0f / d2;
    float8 inv3 = inv2 * sqrt(inv2);
    float8 m_zz = e[EXPANSION_TRACE] - e[EXPANSION_M_XX] - e[EXPANSION_M_YY];
    float8 mx = e[EXPANSION_M_XX] * rx + e[EXPANSION_M_XY] * ry + e[EXPANSION_M_XZ] * rz;
    float8 my = e[EXPANSION_M_YX] * rx + e[EXPANSION_M_YY] * ry + e[EXPANSION_M_YZ] * rz;
    float8 mz = e[EXPANSION_M_ZX] * rx + e[EXPANSION_M_ZY] * ry + m_zz * rz;
    float8 rmr = rx * mx + ry * my + rz * mz;
    float8 w = (e[EXPANSION_AREA_X] * rx + e[EXPANSION_AREA_Y] * ry + e[EXPANSION_AREA_Z] * rz + e[EXPANSION_TRACE]
                - 3.0f * rmr * inv2) * inv3;
    w = *far ? w : (float8)(0.0f);
    float4 q = w.lo + w.hi;
    float2 r = q.lo + q.hi;
    return r.x + r.y;
}

/* Generalised winding numbers (Jacobson 2013) at the points p[i] of `points` (a bit mask, at most 8),
 * with the far-field expansion for every node far enough (far_field); a wide node's eight children
 * are tested and expanded side by side. The points walk the tree together, each stack entry with the
 * mask of the points that open the node: each adds the same terms in the same order as a walk of its
 * own would. */
inline void winding_numbers_points(const float3 *p, int points, float *omega, float beta2,
                                   __global const float8 *wide, __global const float8 *expand,
                                   __global const float8 *packets)
{
    int stack[STACK], stack_m[STACK];
    int sp = 0;
    stack[sp] = 0;
    stack_m[sp++] = points;
    for (int i = 0; i < SUB_VOXELS; ++i) omega[i] = 0.0f;
    while (sp > 0) {
        --sp;
        int node = stack[sp], mask = stack_m[sp];
        int8 ref = as_int8(wide[WIDE_RECORD * node + WIDE_REF]), far, opened = (int8)(0);
        while (mask) {
            int i = lowest_bit(mask);
            mask &= mask - 1;
            omega[i] += far_field(p[i], beta2, expand + EXPANSION_RECORD * node, ref, &far);
            opened |= (~far & (ref != 0)) & (int8)(1 << i);
        }
        int child[WIDTH], points[WIDTH];
        store8i(ref, child);
        store8i(opened, points);
        for (int c = 0; c < WIDTH; ++c) {
            if (!points[c]) continue;
            if (child[c] < 0) {
                __global const float8 *k = packets + PACKET_RECORD * ~child[c];
                for (int m = points[c]; m; m &= m - 1) {
                    int i = lowest_bit(m);
                    omega[i] += packet_solid_angle(p[i], k);
                }
            } else {
                stack[sp] = child[c];
                stack_m[sp++] = points[c];
            }
        }
    }
    for (int i = 0; i < SUB_VOXELS; ++i) omega[i] *= INV_4PI;
}

/* Edge function of p against edge (e0, e1) in 2D, evaluated with the edge's endpoints in a fixed
 * (lexicographic) order so the two triangles sharing an edge get bit-identical values, and 0 broken
 * toward +: a line through a shared edge or vertex is counted exactly once (watertight test). */
inline float edge_sign(float2 e0, float2 e1, float2 p)
{
    bool swap = e0.x > e1.x || (e0.x == e1.x && e0.y > e1.y);
    float2 a = swap ? e1 : e0, b = swap ? e0 : e1;
    float e = (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
    float s = e >= 0.0f ? 1.0f : -1.0f;
    return swap ? -s : s;
}

inline float2 drop_axis(float3 v, int axis)
{
    return axis == 0 ? v.yz : (axis == 1 ? v.zx : v.xy);
}

inline float pick_axis(float3 v, int axis)
{
    return axis == 0 ? v.x : (axis == 1 ? v.y : v.z);
}

/* One row of voxels along `axis` per work-item, over the tile's z layers z0 .. z0 + depth - 1: every
 * triangle the row's line crosses flips bit `axis` of the voxels before the crossing, so bit = parity
 * of crossings toward +infinity. Rows along x and y lie inside the tile. A row along z is cut by the
 * tiles, which come top (high z) first: this tile takes the crossings whose voxel count c falls in
 * its layers (c >= z0, and c < z0 + depth unless it is the top tile), carry[row] holds the parity of
 * those above it, which flips the whole segment, and gains this tile's. The tree search skips nodes
 * whose z extent lies more than a voxel beyond the tile (their crossings are counted elsewhere). */
__kernel void sdf_parity(__global const float4 *tris, __global const float4 *box,
                         __global const uint *leaf_start, int leaf_base,
                         float4 origin, float h, int4 dims, int axis, int z0, int depth,
                         __global uchar *carry, __global uchar *bits)
{
    int row = get_global_id(0);
    int u = (axis + 1) % 3, w = (axis + 2) % 3;
    int nd[3] = {dims.x, dims.y, depth};
    int stride[3] = {1, dims.x, dims.x * dims.y};
    if (row >= nd[u] * nd[w]) return;
    int iu = row % nd[u], iw = row / nd[u];
    int gu = iu + (u == 2 ? z0 : 0), gw = iw + (w == 2 ? z0 : 0);  /* grid indices */
    float o[3] = {origin.x, origin.y, origin.z};
    float3 q;
    float qu = o[u] + (gu + 0.5f) * h, qw = o[w] + (gw + 0.5f) * h;
    q = axis == 0 ? (float3)(0.0f, qu, qw) : (axis == 1 ? (float3)(qw, 0.0f, qu) : (float3)(qu, qw, 0.0f));
    float2 p = drop_axis(q, axis);
    int base = iu * stride[u] + iw * stride[w];
    uchar flip = (uchar)(1 << axis);
    int n = axis == 2 ? dims.z : nd[axis];
    bool along_z = axis == 2;
    int lo = along_z ? z0 : 0;             /* the segment: grid indices lo .. hi - 1 */
    int hi = along_z ? z0 + depth : n;
    int top = !along_z || hi >= n;          /* counts c >= hi belong to this segment too */
    float z_lo = o[2] + (lo - 1.5f) * h, z_hi = o[2] + (hi + 1.5f) * h;
    uchar passed = 0;                       /* parity of this tile's crossings (carry for the next) */

    int stack[STACK];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        int node = stack[--sp];
        float3 blo = box[2 * node].xyz, bhi = box[2 * node + 1].xyz;
        float2 lo2 = drop_axis(blo, axis), hi2 = drop_axis(bhi, axis);
        if (p.x < lo2.x || p.x > hi2.x || p.y < lo2.y || p.y > hi2.y) continue;
        if (along_z && (bhi.z < z_lo || (!top && blo.z > z_hi))) continue;
        if (node < leaf_base) {
            stack[sp++] = 2 * node + 1;
            stack[sp++] = 2 * node + 2;
            continue;
        }
        int leaf = node - leaf_base;
        uint end = leaf_start[leaf + 1];
        for (uint t = leaf_start[leaf]; t < end; ++t) {
            float3 A = tris[3 * t].xyz, B = tris[3 * t + 1].xyz, C = tris[3 * t + 2].xyz;
            float2 a = drop_axis(A, axis), b = drop_axis(B, axis), c = drop_axis(C, axis);
            float area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
            if (area == 0.0f) continue;  /* edge-on: its neighbours carry the crossing */
            float sa = edge_sign(b, c, p), sb = edge_sign(c, a, p), sc = edge_sign(a, b, p);
            if (sa != sb || sb != sc) continue;
            /* crossing point along the axis from barycentric weights */
            float wa = (c.x - b.x) * (p.y - b.y) - (c.y - b.y) * (p.x - b.x);
            float wb = (a.x - c.x) * (p.y - c.y) - (a.y - c.y) * (p.x - c.x);
            float wc = area - wa - wb;
            float at = (wa * pick_axis(A, axis) + wb * pick_axis(B, axis) + wc * pick_axis(C, axis)) / area;
            /* voxels whose centre lies before the crossing: i + 0.5 < (at - o) / h */
            float k = ceil((at - o[axis]) / h - 0.5f);
            int count = (int)clamp(k, 0.0f, (float)n);
            if (count < lo || (!top && count >= hi)) continue;
            if (along_z) passed ^= flip;
            int end_i = count < hi ? count : hi;
            for (int i = lo; i < end_i; ++i)
                bits[base + (i - lo) * stride[axis]] ^= flip;
        }
    }
    if (along_z) {
        uchar above = carry[row];
        if (above)
            for (int i = 0; i < depth; ++i)
                bits[base + i * stride[2]] ^= above;
        carry[row] = above ^ passed;
    }
}

/* Winding numbers at points of a lattice (`lattice` points along x, y, z; point (x, y, z) at
 * base + (x, y, z + z_offset) * spacing, its result at winding[(z * lattice.y + y) * lattice.x + x]),
 * in blocks of 2^3: block index[i] (x fastest over the lattice's blocks) holds the points
 * 2 block + (dx, dy, dz); those of mask[i] (bit dx + 2 dy + 4 dz) walk the tree together
 * (winding_numbers_points); the others are left as they are. The host lists brick corners, sub-brick
 * corners and the sub-bricks of voxels that neither decides, a tile at a time (envbake/sdf.py
 * _WindingSign). */
__kernel void sdf_winding_blocks(__global const float8 *wide, __global const float8 *expand,
                                 __global const float8 *packets, float beta, float4 base, float spacing,
                                 int4 lattice, int z_offset, int item_offset, int count,
                                 __global const int *index, __global const uchar *mask,
                                 __global float *winding)
{
    int i = get_global_id(0) + item_offset;
    if (i >= count) return;
    int j = index[i], bx = (lattice.x + 1) / 2, by = (lattice.y + 1) / 2;
    int4 first = 2 * (int4)(j % bx, (j / bx) % by, j / (bx * by), 0);
    float3 p[SUB_VOXELS];
    for (int k = 0; k < SUB_VOXELS; ++k) {
        int4 v = first + (int4)(k % 2, (k / 2) % 2, k / 4 + z_offset, 0);
        p[k] = base.xyz + (float3)((float)v.x, (float)v.y, (float)v.z) * spacing;
    }
    float omega[SUB_VOXELS];
    int points = mask[i];
    winding_numbers_points(p, points, omega, beta * beta, wide, expand, packets);
    for (; points; points &= points - 1) {
        int k = lowest_bit(points);
        int4 v = first + (int4)(k % 2, (k / 2) % 2, k / 4, 0);
        winding[(v.z * lattice.y + v.y) * lattice.x + v.x] = omega[k];
    }
}

/* Lattice points of a sparse bake, 8 a work-item (points 8 g .. 8 g + 7 walk the tree together):
 * point i at base + points[i].xyz * spacing, as sdf_winding_blocks places them, so a point's value
 * is the dense bake's at the same lattice point. */
inline int lattice_points(__global const int4 *points, int count, float4 base, float spacing, float3 *p)
{
    int first = SUB_VOXELS * get_global_id(0), mask = 0;
    for (int k = 0; k < SUB_VOXELS; ++k) {
        p[k] = (float3)(0.0f);
        if (first + k >= count) continue;
        int4 v = points[first + k];
        p[k] = base.xyz + (float3)((float)v.x, (float)v.y, (float)v.z) * spacing;
        mask |= 1 << k;
    }
    return mask;
}

/* Winding numbers at listed lattice points (lattice_points; winding_numbers_points). */
__kernel void sdf_winding_points(__global const float8 *wide, __global const float8 *expand,
                                 __global const float8 *packets, float beta, float4 base, float spacing,
                                 __global const int4 *points, int count, __global float *winding)
{
    float3 p[SUB_VOXELS];
    int mask = lattice_points(points, count, base, spacing, p);
    if (!mask) return;
    float omega[SUB_VOXELS];
    winding_numbers_points(p, mask, omega, beta * beta, wide, expand, packets);
    for (int first = SUB_VOXELS * get_global_id(0); mask; mask &= mask - 1) {
        int k = lowest_bit(mask);
        winding[first + k] = omega[k];
    }
}

/* Unsigned distances from listed lattice points (lattice_points) to the mesh, an ordered search each. */
__kernel void sdf_point_distance(__global const float8 *wide, __global const float8 *packets, float4 base,
                                 float spacing, __global const int4 *points, int count, __global float *dist)
{
    float3 p[SUB_VOXELS];
    int mask = lattice_points(points, count, base, spacing, p);
    if (!mask) return;
    float best[SUB_VOXELS];
    int nearest[SUB_VOXELS];
    for (int k = 0; k < SUB_VOXELS; ++k) {
        best[k] = mask >> k & 1 ? INFINITY : 0.0f;
        nearest[k] = 0;
    }
    nearest_dist2_points(p, mask, best, nearest, true, wide, packets);
    for (int first = SUB_VOXELS * get_global_id(0); mask; mask &= mask - 1) {
        int k = lowest_bit(mask);
        dist[first + k] = sqrt(best[k]);
    }
}

/* Winding numbers at listed bricks' voxels (a sparse bake's): work-item j takes sub-brick s of brick
 * k = bricks[k] (grid coordinates), where index[j] = 8 k + s, its voxels i whose bit is set in
 * mask[j] (voxel (i % 2, i / 2 % 2, i / 4) of the sub-brick, placed as sdf_winding_blocks places
 * them: base is the first voxel's centre), into winding[64 k + x + 4 y + 16 z] (x, y, z within the
 * brick). The host lists only the sub-bricks that hold such voxels. */
__kernel void sdf_winding_bricks(__global const float8 *wide, __global const float8 *expand,
                                 __global const float8 *packets, float beta, float4 base, float spacing,
                                 __global const int4 *bricks, __global const int *index,
                                 __global const uchar *mask, int item_offset, int count, __global float *winding)
{
    int j = get_global_id(0) + item_offset;  /* launched in chunks */
    if (j >= count) return;
    int item = index[j], points = mask[j];
    int k = item / SUBS_PER_BRICK, s = item % SUBS_PER_BRICK;
    int4 b = bricks[k];
    int4 within = (int4)(SUB * (s % 2), SUB * ((s / 2) % 2), SUB * (s / 4), 0);
    int4 first = (int4)(b.x * BRICK, b.y * BRICK, b.z * BRICK, 0) + within;
    float3 p[SUB_VOXELS];
    for (int i = 0; i < SUB_VOXELS; ++i) {
        int4 v = first + (int4)(i % 2, (i / 2) % 2, i / 4, 0);
        p[i] = base.xyz + (float3)((float)v.x, (float)v.y, (float)v.z) * spacing;
    }
    float omega[SUB_VOXELS];
    winding_numbers_points(p, points, omega, beta * beta, wide, expand, packets);
    for (; points; points &= points - 1) {
        int i = lowest_bit(points);
        int4 v = within + (int4)(i % 2, (i / 2) % 2, i / 4, 0);
        winding[BRICK_VOXELS * k + (v.z * BRICK + v.y) * BRICK + v.x] = omega[i];
    }
}
