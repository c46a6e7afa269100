/* common.h — envbake's direction conventions, included by every kernel (twin: envbake/cube.py).
 *
 * World: right-handed, +Y up. Equirect: u = 0.5 + atan2(z, x)/2pi, v = acos(y)/pi (v = 0 top row).
 * Cube: faces +X -X +Y -Y +Z -Z (0..5), OpenGL/Vulkan major-axis table; texel (i, j) of an
 * N-face is centred at s = (i + 0.5)/N, t = (j + 0.5)/N, row j = 0 first in memory.
 * Cube images are stored face-major, each face row-major: index ((face * N + j) * N + i).
 */
#ifndef ENVBAKE_COMMON_H
#define ENVBAKE_COMMON_H

#define PI_F 3.14159265358979323846f

/* Unnormalised direction of face coordinates sc, tc in [-1, 1] (sc = 2s - 1, tc = 2t - 1). */
inline float3 face_dir(int face, float sc, float tc)
{
    switch (face) {
    case 0: return (float3)(1.0f, -tc, -sc);
    case 1: return (float3)(-1.0f, -tc, sc);
    case 2: return (float3)(sc, 1.0f, tc);
    case 3: return (float3)(sc, -1.0f, -tc);
    case 4: return (float3)(sc, -tc, 1.0f);
    default: return (float3)(-sc, -tc, -1.0f);
    }
}

/* Face and (s, t) in [0, 1] of direction d; ties go to x, then y (as envbake/cube.py). */
inline int dir_to_face(float3 d, float *s, float *t)
{
    float ax = d.x < 0.0f ? -d.x : d.x, ay = d.y < 0.0f ? -d.y : d.y, az = d.z < 0.0f ? -d.z : d.z;
    int face;
    float sc, tc, ma;
    if (ax >= ay && ax >= az) {
        ma = ax;
        if (d.x > 0.0f) { face = 0; sc = -d.z; tc = -d.y; }
        else            { face = 1; sc = d.z;  tc = -d.y; }
    } else if (ay >= az) {
        ma = ay;
        if (d.y > 0.0f) { face = 2; sc = d.x; tc = d.z; }
        else            { face = 3; sc = d.x; tc = -d.z; }
    } else {
        ma = az;
        if (d.z > 0.0f) { face = 4; sc = d.x;  tc = -d.y; }
        else            { face = 5; sc = -d.x; tc = -d.y; }
    }
    *s = 0.5f * (sc / ma + 1.0f);
    *t = 0.5f * (tc / ma + 1.0f);
    return face;
}

inline float3 equirect_dir(float u, float v)
{
    float phi = (u - 0.5f) * 2.0f * PI_F;
    float theta = v * PI_F;
    float st = sin(theta);
    return (float3)(st * cos(phi), cos(theta), st * sin(phi));
}

/* atan(t) for t in [0, 1] (t2 = t^2), scalar or vector: Abramowitz & Stegun 4.4.49, |error| <= 2e-8. */
#define ATAN01(t, t2) ((t) * (1.0f + (t2) * (-0.3333314528f + (t2) * (0.1999355085f + (t2) * (-0.1420889944f + \
    (t2) * (0.1065626393f + (t2) * (-0.0752896400f + (t2) * (0.0429096138f + (t2) * (-0.0161657367f + \
    (t2) * 0.0028662257f)))))))))

/* atan2(y, x) in (-pi, pi]: Abramowitz & Stegun 4.4.49 on [0, 1] (|error| <= 2e-8) with octant
 * reduction, in plain arithmetic (PoCL's atan2 and acos are out-of-line calls, several times slower). */
inline float atan2_poly(float y, float x)
{
    float ax = x < 0.0f ? -x : x, ay = y < 0.0f ? -y : y;
    float big = ax > ay ? ax : ay, small = ax > ay ? ay : ax;
    if (big == 0.0f)
        return x < 0.0f ? (y < 0.0f ? -PI_F : PI_F) : (y < 0.0f ? -0.0f : 0.0f);
    float t = small / big, t2 = t * t;
    float a = ATAN01(t, t2);
    if (ay > ax) a = 0.5f * PI_F - a;
    if (x < 0.0f) a = PI_F - a;
    return y < 0.0f ? -a : a;
}

inline float8 abs8(float8 x) { return as_float8(as_uint8(x) & 0x7fffffffu); }  /* clear the sign bit: one AND */

/* atan2 of float8 lanes: ATAN01 with octant reduction, in plain arithmetic (vector ?: per lane). */
inline float8 atan2_8(float8 y, float8 x)
{
    float8 ax = abs8(x), ay = abs8(y);
    int8 steep = ay > ax;
    float8 big = steep ? ay : ax, small = steep ? ax : ay;
    float8 t = big > 0.0f ? small / big : (float8)(0.0f), t2 = t * t;
    float8 a = ATAN01(t, t2);
    a = steep ? 0.5f * PI_F - a : a;
    a = x < 0.0f ? PI_F - a : a;
    return y < 0.0f ? -a : a;
}

inline float2 dir_to_equirect(float3 d)
{
    /* v = acos(y / |d|) = atan2(sqrt(x^2 + z^2), y) */
    return (float2)(0.5f + atan2_poly(d.z, d.x) * (0.5f / PI_F),
                    atan2_poly(sqrt(d.x * d.x + d.z * d.z), d.y) * (1.0f / PI_F));
}

/* Rotate about +Y by the angle whose cosine and sine are c, s (right-handed: +X toward -Z). */
inline float3 rotate_y(float3 d, float c, float s)
{
    return (float3)(c * d.x + s * d.z, d.y, -s * d.x + c * d.z);
}

/* Bilinear equirect lookup of an RGBA float image (w x h); wraps in u, clamps in v. */
inline float4 sample_equirect(__global const float4 *img, int w, int h, float u, float v)
{
    float x = u * (float)w - 0.5f;
    float y = v * (float)h - 0.5f;
    float x0f = floor(x), y0f = floor(y);
    float fx = x - x0f, fy = y - y0f;
    int x0 = (int)x0f % w;
    if (x0 < 0) x0 += w;
    int x1 = x0 + 1 == w ? 0 : x0 + 1;
    int y0 = (int)y0f, y1 = y0 + 1;
    y0 = y0 < 0 ? 0 : (y0 > h - 1 ? h - 1 : y0);
    y1 = y1 < 0 ? 0 : (y1 > h - 1 ? h - 1 : y1);
    float4 a = img[y0 * w + x0], b = img[y0 * w + x1], c = img[y1 * w + x0], e = img[y1 * w + x1];
    float4 top = a + (b - a) * fx, bottom = c + (e - c) * fx;  /* plain lerps: PoCL calls mix out of line */
    return top + (bottom - top) * fy;
}

/* Texel (i, j) of `face` in an n-face cube; taps off the face are taken from the neighbour
 * face's texel that holds the tap's direction (face plane extended), which makes filtering seamless. */
inline float4 cube_texel(__global const float4 *cube, int n, int face, int i, int j)
{
    if (i < 0 || i >= n || j < 0 || j >= n) {
        float inv = 2.0f / (float)n;
        float3 d = face_dir(face, ((float)i + 0.5f) * inv - 1.0f, ((float)j + 0.5f) * inv - 1.0f);
        float s, t;
        face = dir_to_face(d, &s, &t);
        i = clamp((int)floor(s * (float)n), 0, n - 1);
        j = clamp((int)floor(t * (float)n), 0, n - 1);
    }
    return cube[(face * n + j) * n + i];
}

/* Seamless bilinear lookup of an n-face RGBA cube in direction d. */
inline float4 sample_cube(__global const float4 *cube, int n, float3 d)
{
    float s, t;
    int face = dir_to_face(d, &s, &t);
    /* x, y >= -0.5, so truncating x + 1 floors it; plain lerps (PoCL calls floor and mix out of line) */
    float x = s * (float)n - 0.5f, y = t * (float)n - 0.5f;
    int x0 = (int)(x + 1.0f) - 1, y0 = (int)(y + 1.0f) - 1;
    float fx = x - (float)x0, fy = y - (float)y0;
    float4 a, b, c, e;
    if (x0 >= 0 && y0 >= 0 && x0 + 1 < n && y0 + 1 < n) {  /* interior: no neighbour look-ups */
        __global const float4 *p = cube + (face * n + y0) * n + x0;
        a = p[0], b = p[1], c = p[n], e = p[n + 1];
    } else {
        a = cube_texel(cube, n, face, x0, y0), b = cube_texel(cube, n, face, x0 + 1, y0);
        c = cube_texel(cube, n, face, x0, y0 + 1), e = cube_texel(cube, n, face, x0 + 1, y0 + 1);
    }
    float4 top = a + (b - a) * fx, bottom = c + (e - c) * fx;
    return top + (bottom - top) * fy;
}

/* Solid angle of the triangle a, b, c seen from the origin (Van Oosterom & Strackee), written
 * with edge differences so tiny texels keep float32 precision. */
inline float triangle_solid_angle(float3 a, float3 b, float3 c)
{
    float triple = fabs(dot(a, cross(b - a, c - a)));
    float la = length(a), lb = length(b), lc = length(c);
    float denom = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la;
    return 2.0f * atan2(triple, denom);
}

/* float32 -> the half bits a file stores at dst[4 i .. 4 i + 3]: NaN -> 0 and clamped to +-65504
 * first (a file never gets an Inf), then round to nearest even (what numpy's astype(float16) does).
 * In integer arithmetic (F. Giesen's float_to_half_fast3_rtne), inline: PoCL calls vstore_half
 * and isnan out of line. dst + 4 i must be 8-byte aligned. */
inline void store_half4(float4 v, size_t i, __global half *dst)
{
    uint4 bits = as_uint4(v), mag = bits & 0x7fffffffu;
    int4 nan = mag > 0x7f800000u;
    uint4 sign = nan ? (uint4)(0u) : (bits >> 16) & 0x8000u;
    mag = nan ? (uint4)(0u) : (mag > 0x477fe000u ? (uint4)(0x477fe000u) : mag);
    /* normal halves: rebias the exponent (15 - 127) and round the 13 dropped bits to even;
     * below 2^-14 the float adder rounds the subnormal's bits into place against 0.5 */
    uint4 normal = (mag + 0xc8000fffu + ((mag >> 13) & 1u)) >> 13;
    uint4 subnormal = as_uint4(as_float4(mag) + 0.5f) - 0x3f000000u;
    ((__global ushort4 *)dst)[i] = convert_ushort4((mag < 0x38800000u ? subnormal : normal) | sign);
}

/* Exact solid angle of texel (i, j) of an n-face (the same on every face). */
inline float texel_solid_angle(int n, int i, int j)
{
    float inv = 2.0f / (float)n;
    float x0 = (float)i * inv - 1.0f, x1 = (float)(i + 1) * inv - 1.0f;
    float y0 = (float)j * inv - 1.0f, y1 = (float)(j + 1) * inv - 1.0f;
    float3 a = (float3)(x0, y0, 1.0f), b = (float3)(x1, y0, 1.0f);
    float3 c = (float3)(x1, y1, 1.0f), d = (float3)(x0, y1, 1.0f);
    return triangle_solid_angle(a, b, c) + triangle_solid_angle(a, c, d);
}

#endif
