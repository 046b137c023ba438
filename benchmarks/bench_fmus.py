"""Per-step cost of the CmmPlant and ServoLoop FMUs: from C, through raw ctypes, through FMPy.

The C figure comes from a small harness compiled here that loads the FMU's
shared library with dlopen and calls fmi2SetReal + fmi2DoStep (0.25 ms
communication step = 4 RK4 sub-steps for the plant) in a tight loop.

    python benchmarks/bench_fmus.py
"""

import ctypes
import shutil
import subprocess
import tempfile
import time
import zipfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cmmvib.fmus.build import _fmi_header_dir, ensure_built

STEP = 2.5e-4
N = 200_000

HARNESS = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"
static void logger(fmi2ComponentEnvironment e, fmi2String i, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)i; (void)s; (void)c; fprintf(stderr, "%s\n", m);
}
int main(int argc, char **argv) {
    void *h = dlopen(argv[1], RTLD_NOW);
    if (!h) { fprintf(stderr, "%s\n", dlerror()); return 1; }
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exitm = (fmi2ExitInitializationModeTYPE *)dlsym(h, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *setr = (fmi2SetRealTYPE *)dlsym(h, "fmi2SetReal");
    fmi2GetRealTYPE *getr = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
    fmi2DoStepTYPE *step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = inst("bench", fmi2CoSimulation, argv[2], "", &cb, 0, 0);
    unsigned int in = (unsigned int)atoi(argv[3]), out = (unsigned int)atoi(argv[4]);
    long n = atol(argv[5]);
    double h_step = 2.5e-4, v, y = 0;
    struct timespec t0, t1;
    setup(c, 0, 0, 0.0, 0, 0); enter(c); exitm(c);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < n; k++) {
        v = 0.1 * (double)((k / 4000) % 2);
        setr(c, &in, 1, &v);
        if (step(c, k * h_step, h_step, 1) != fmi2OK) return 2;
        getr(c, &out, 1, &y);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.6f\n", ((t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec)) / n * 1e6);
    return 0;
}
"""

IO = {"CmmPlant": ("motor_torque", "accelerometer"), "ServoLoop": ("velocity_command", "motor_torque")}


def c_cost(name, tmp):
    fmu = ensure_built(name)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with zipfile.ZipFile(fmu) as zf:
        so = [n for n in zf.namelist() if n.startswith("binaries/")][0]
        zf.extract(so, tmp)
    exe = Path(tmp) / "harness"
    if not exe.exists():
        src = Path(tmp) / "harness.c"
        src.write_text(HARNESS)
        subprocess.run([shutil.which("cc") or "gcc", "-O2", "-I", str(_fmi_header_dir()), str(src), "-o", str(exe),
                        "-ldl"], check=True)
    i, o = IO[name]
    out = subprocess.run([str(exe), str(Path(tmp) / so), md.guid, str(vr[i]), str(vr[o]), str(N)],
                         capture_output=True, text=True, check=True)
    return float(out.stdout)


def fmpy_costs(name, n=20_000):
    path = str(ensure_built(name))
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=name, instanceName="bench")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    i, o = IO[name]
    t0 = time.perf_counter()
    for k in range(n):
        slave.setReal([vr[i]], [0.1])
        slave.doStep(k * STEP, STEP)
        slave.getReal([vr[o]])
    wrapped = (time.perf_counter() - t0) / n * 1e6
    # raw ctypes: the functions fmpy loaded, called without its Python wrappers
    dll = slave.dll
    set_real, get_real, do_step = dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep
    do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    vr_in = (ctypes.c_uint * 1)(vr[i])
    vr_out = (ctypes.c_uint * 1)(vr[o])
    val_in = (ctypes.c_double * 1)(0.1)
    val_out = (ctypes.c_double * 1)()
    comp = slave.component
    t_now = n * STEP
    t0 = time.perf_counter()
    for k in range(n):
        set_real(comp, vr_in, 1, val_in)
        if do_step(comp, t_now + k * STEP, STEP, 1) != 0:
            raise RuntimeError("fmi2DoStep failed")
        get_real(comp, vr_out, 1, val_out)
    raw = (time.perf_counter() - t0) / n * 1e6
    slave.terminate()
    slave.freeInstance()
    return wrapped, raw


def main():
    print(f"per communication step of {STEP * 1e3:.2f} ms (set one input, doStep, get one output), microseconds")
    print(f"{'model':>10} {'C harness':>10} {'raw ctypes':>11} {'fmpy API':>9} {'fmpy/C':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("CmmPlant", "ServoLoop"):
            c = c_cost(name, tmp)
            wrapped, raw = fmpy_costs(name)
            print(f"{name:>10} {c:>10.3f} {raw:>11.2f} {wrapped:>9.2f} {wrapped / c:>7.1f}")


if __name__ == "__main__":
    main()
