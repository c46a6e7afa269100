"""Oclgrind 21.10's uninitialised-value check (OCLGRIND_UNINITIALIZED=1): the four bugs of its plugin
that envbake's kernels meet, each on a minimal kernel and host program (docs/runtime.md, Oclgrind).

    python docs/oclgrind_uninitialized.py

Each case runs twice in a child process, as written (the bug: a segfault or "Uninitialized" reports
on a program that reads nothing it did not write) and with the one change that avoids it (clean),
which tests/test_oclgrind.py applies to envbake's run. Needs Debian's `oclgrind` and pyopencl; the
script registers Oclgrind through an ICD folder of its own (OCL_ICD_VENDORS).
"""

import os
import subprocess
import sys
import tempfile

SETUP = """
import threading, numpy as np, pyopencl as cl
mf = cl.mem_flags
device = cl.get_platforms()[0].get_devices()[0]
def build(ctx, src):  # pyopencl's binary cache would ignore OCLGRIND_BUILD_OPTIONS
    return cl.Program(ctx, src).build(cache_dir=False)
"""
CASES = {
    # The plugin's shadow memory pool is per host thread (made with the context): a kernel enqueued
    # from another thread dereferences a null pool (Uninitialized::kernelBegin -> MemoryPool::alloc).
    # envbake's runtime.open_early makes the context on a thread.
    "context made on another host thread": ("""
made = {}
t = threading.Thread(target=lambda: made.update(ctx=cl.Context([device]))); t.start(); t.join()
ctx = made["ctx"]""", """
ctx = cl.Context([device])""", {}, """
q = cl.CommandQueue(ctx)
prg = build(ctx, "__kernel void k(__global float *a) { a[get_global_id(0)] = 1.0f; }")
a = np.zeros(4, np.float32)
buf = cl.Buffer(ctx, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=a)
prg.k(q, (4,), None, buf); cl.enqueue_copy(q, a, buf)"""),
    # It learns that global memory holds values only from host stores (COPY_HOST_PTR, writes): the
    # host memory of a USE_HOST_PTR buffer (envbake's Runtime.wrap) is all "uninitialised".
    "USE_HOST_PTR buffer": ("""
flag = mf.USE_HOST_PTR""", """
flag = mf.COPY_HOST_PTR""", {}, """
ctx = cl.Context([device]); q = cl.CommandQueue(ctx)
prg = build(ctx, '''__kernel void k(__global const float *s, __global float *a)
{ int i = get_global_id(0); a[i] = s[i] + 1.0f; }''')
s = np.arange(4, dtype=np.float32)
a = cl.Buffer(ctx, mf.WRITE_ONLY, 16)
prg.k(q, (4,), None, cl.Buffer(ctx, mf.READ_ONLY | flag, hostbuf=s), a)
cl.enqueue_copy(q, s, a)"""),
    # Its shufflevector handler compares a mask lane with llvm::Value::UndefValueVal (a value-kind
    # number) instead of the undef lane's -1, so an undef lane reads its shadow 12 bytes before the
    # second operand's: a segfault (Uninitialized::instructionExecuted, memcpy). LLVM's optimiser
    # makes `shufflevector <2 x float> %v, poison, <1, undef>` of `v.x + v.y` on a float2 (envbake's
    # resample_to_cube: aju.x + aju.y); unoptimised (-cl-opt-disable), the kernel has no shuffle.
    "float2 v.x + v.y (an undef shuffle lane)": ("", "", {"OCLGRIND_BUILD_OPTIONS": "-cl-opt-disable"}, """
ctx = cl.Context([device]); q = cl.CommandQueue(ctx)
prg = build(ctx, '''__kernel void k(__global const float2 *a, __global float *b)
{ int i = get_global_id(0); float2 v = a[i] * 2.0f; b[i] = v.x + v.y; }''')
a = np.arange(8, dtype=np.float32); b = np.empty(4, np.float32)
bb = cl.Buffer(ctx, mf.WRITE_ONLY, 16)
prg.k(q, (4,), None, cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a), bb)
cl.enqueue_copy(q, b, bb)"""),
    # Releasing a buffer leaves its shadow behind (the plugin has no deallocation hook); the next
    # buffer made in that slot without a host store inherits it, and its size: a kernel's writes past
    # it are dropped and read back as uninitialised (here 60 of 64 values).
    "buffer in a released buffer's slot": ("""
small.release()""", "", {}, """
ctx = cl.Context([device]); q = cl.CommandQueue(ctx)
prg = build(ctx, '''__kernel void fill(__global float *b) { b[get_global_id(0)] = 1.0f; }
__kernel void copy(__global const float *b, __global float *c) { int i = get_global_id(0); c[i] = b[i]; }''')
small = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.zeros(4, np.float32))
{change}
b, c = cl.Buffer(ctx, mf.READ_WRITE, 256), cl.Buffer(ctx, mf.READ_WRITE, 256)
prg.fill(q, (64,), None, b); prg.copy(q, (64,), None, b, c)
out = np.empty(64, np.float32); cl.enqueue_copy(q, out, c)"""),
}


def run(code: str, env: dict) -> str:
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if proc.returncode < 0:
        return f"killed by signal {-proc.returncode}"
    if proc.returncode:
        return f"exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1]}"
    reports = proc.stderr.count("Uninitialized value")
    if reports:
        return f"{reports} 'Uninitialized value' reports"
    return f"stderr: {proc.stderr.strip()[:200]}" if proc.stderr.strip() else "clean"


def main() -> None:
    with tempfile.TemporaryDirectory() as vendors:
        with open(os.path.join(vendors, "oclgrind.icd"), "w") as f:
            f.write("/usr/lib/oclgrind/liboclgrind-rt-icd.so\n")
        env = dict(os.environ, OCL_ICD_VENDORS=vendors, OCLGRIND_UNINITIALIZED="1")
        for name, (bug, avoided, avoided_env, program) in CASES.items():
            def code(change):
                return SETUP + (program.replace("{change}", change) if "{change}" in program
                                else change + program)
            print(f"{name}:\n  as written: {run(code(bug), env)}\n"
                  f"  avoided:    {run(code(avoided), dict(env, **avoided_env))}")


if __name__ == "__main__":
    main()
