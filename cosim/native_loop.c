/* The master's inner loop in C, for the communication points at which only FMUs are due.
 *
 * cmmvib.cosim.master.Master runs every communication point as a list of operations (see
 * its module docstring: events, outputs in dependency order, remaining inputs, observers,
 * steps). At the points where every due slave is an FMI 2.0 or 3.0 co-simulation FMU the same
 * operations are only calls of the FMUs' C functions and copies between their buffers, and
 * Python's cost per call (about 1 us each, some ten calls per point at 4000 points per
 * simulated second) is most of the run. cmmvib.cosim.native turns those points' operations
 * into the program below, once per run, and this loop runs as many points as it is told in
 * one call, in exactly the order the Python loop would.
 *
 * A program is a flat array of operations of FIELDS int64 each:
 *   kind, position (in the Python plan, for error reports), then per kind:
 *   LINK    target double *, source double *               (a connection: one value copied)
 *   SET     fmi2SetReal, component, vr array, count, values (inputs to the FMU)
 *   GET     fmi2GetReal, component, vr array, count, values (outputs; finite or a failure)
 *   STEP    fmi2DoStep, component, step [ns], int64 * time after the step
 *   SET3, GET3, STEP3   the same with the FMI 3.0 functions (fmi3SetFloat64, fmi3GetFloat64,
 *           fmi3DoStep); STEP3 takes a pointer to its step_flags after the time pointer, and
 *           a step that asks to terminate or returns early fails for that reason
 *   SINK    frame double *, width, row buffer double *, int64 * row count, capacity
 *           (a copy of the frame into an observer's own buffer, e.g. the MCAP logger's
 *           block; when it is full the loop stops after the point, so that Python empties it)
 * Pointers are stored as integers. slot_first[s] .. slot_first[s + 1] are the operations of
 * slot s of the decimation period; native[s] is 0 where a slot needs Python (a Python slave
 * is due), and the loop stops there.
 *
 * Times are computed as the Python loop computes them (an int64 count of nanoseconds times
 * 1e-9 in double), so an FMU sees bit for bit the same arguments on either path.
 */

#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*set_float64_fn)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*get_float64_fn)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*do_step3_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* The output arguments of fmi3DoStep (cmmvib.cosim.fmu3_slave._StepFlags). */
struct step_flags {
    bool event_handling_needed;
    bool terminate_simulation;
    bool early_return;
    double last_successful_time;
};

enum { OP_LINK = 1, OP_SET = 2, OP_GET = 3, OP_STEP = 4, OP_SINK = 6,
       OP_SET3 = 7, OP_GET3 = 8, OP_STEP3 = 9 };
enum { FIELDS = 9 };

/* Why the loop stopped at an operation (run[9]): an FMI status worse than warning (in
 * run[7]; a status the standard does not define, e.g. negative, passes as in Python), an
 * output that is NaN or infinite, an FMI 3.0 step that asked to terminate or returned early,
 * a sink that was full before a copy (Python did not empty it) or an unknown operation (both
 * bugs of the caller). */
enum { FAILED_STATUS = 1, FAILED_NON_FINITE = 2, FAILED_FLAGGED = 3, FAILED_SINK_FULL = 4,
       FAILED_UNKNOWN_OPERATION = 5 };

/* The Python port's test of the values read: the sum of squares is finite. */
static int finite_values(const double *values, int64_t count) {
    double sum = 0.0;
    for (int64_t j = 0; j < count; ++j) sum += values[j] * values[j];
    return isfinite(sum);
}

int cmmvib_native_fields(void) { return FIELDS; }

/* The arguments that change from call to call, in one int64 array `run`:
 *   run[0] period, run[1] first point, run[2] points to run, run[3] start [ns],
 *   run[4] base step [ns]; on return run[5] the points completed, run[6] the index in `ops`
 *   of the operation that failed (-1 when none did), run[7] its FMI status, run[8] 1 if a
 *   sink is full, run[9] why the operation failed (FAILED_...).
 * The loop runs points run[1] .. run[1] + run[2] - 1, and stops early at a slot that needs
 * Python, after a point that filled a sink, or inside a point at a failure (an FMI status
 * worse than warning, a non-finite output); run[5] then counts the points completed
 * before it. */
void cmmvib_native_run(const int64_t *ops, const int64_t *slot_first, const int64_t *native,
                       int64_t *run) {
    const int64_t period = run[0], first_step = run[1], steps = run[2];
    const int64_t start_ns = run[3], base_ns = run[4];
    run[5] = steps;
    run[6] = -1;
    run[7] = 0;
    run[8] = 0;
    run[9] = 0;
    for (int64_t k = 0; k < steps; ++k) {
        int64_t n = first_step + k;
        int64_t slot = n % period;
        if (!native[slot]) {
            run[5] = k;
            return;
        }
        int64_t time_ns = start_ns + n * base_ns;
        double time_s = (double)time_ns * 1e-9;
        for (int64_t i = slot_first[slot]; i < slot_first[slot + 1]; ++i) {
            const int64_t *op = ops + FIELDS * i;
            int status = 0, failed = 0;
            switch (op[0]) {
            case OP_LINK:
                *(double *)(intptr_t)op[2] = *(const double *)(intptr_t)op[3];
                break;
            case OP_SET:
                status = ((set_real_fn)(intptr_t)op[2])((void *)(intptr_t)op[3],
                                                        (const unsigned int *)(intptr_t)op[4],
                                                        (size_t)op[5], (const double *)(intptr_t)op[6]);
                break;
            case OP_GET: {
                double *values = (double *)(intptr_t)op[6];
                status = ((get_real_fn)(intptr_t)op[2])((void *)(intptr_t)op[3],
                                                        (const unsigned int *)(intptr_t)op[4],
                                                        (size_t)op[5], values);
                if (status <= 1 && !finite_values(values, op[5])) failed = FAILED_NON_FINITE;
                break;
            }
            case OP_SET3:
                status = ((set_float64_fn)(intptr_t)op[2])((void *)(intptr_t)op[3],
                                                           (const unsigned int *)(intptr_t)op[4],
                                                           (size_t)op[5], (const double *)(intptr_t)op[6],
                                                           (size_t)op[5]);
                break;
            case OP_GET3: {
                double *values = (double *)(intptr_t)op[6];
                status = ((get_float64_fn)(intptr_t)op[2])((void *)(intptr_t)op[3],
                                                           (const unsigned int *)(intptr_t)op[4],
                                                           (size_t)op[5], values, (size_t)op[5]);
                if (status <= 1 && !finite_values(values, op[5])) failed = FAILED_NON_FINITE;
                break;
            }
            case OP_STEP3: {
                struct step_flags *flags = (struct step_flags *)(intptr_t)op[6];
                status = ((do_step3_fn)(intptr_t)op[2])(
                    (void *)(intptr_t)op[3], time_s, (double)op[4] * 1e-9, true,
                    &flags->event_handling_needed, &flags->terminate_simulation,
                    &flags->early_return, &flags->last_successful_time);
                if (status <= 1 && (flags->terminate_simulation || flags->early_return))
                    failed = FAILED_FLAGGED;
                else if (status <= 1)
                    *(int64_t *)(intptr_t)op[5] = time_ns + op[4];
                break;
            }
            case OP_STEP:
                status = ((do_step_fn)(intptr_t)op[2])((void *)(intptr_t)op[3], time_s,
                                                       (double)op[4] * 1e-9, 1);
                if (status <= 1) *(int64_t *)(intptr_t)op[5] = time_ns + op[4];
                break;
            case OP_SINK: {
                int64_t width = op[3];
                int64_t *count = (int64_t *)(intptr_t)op[5];
                if (*count >= op[6]) {
                    failed = FAILED_SINK_FULL;
                    break;
                }
                memcpy((double *)(intptr_t)op[4] + *count * width, (const double *)(intptr_t)op[2],
                       (size_t)width * sizeof(double));
                *count += 1;
                if (*count >= op[6]) run[8] = 1;
                break;
            }
            default:
                failed = FAILED_UNKNOWN_OPERATION;
            }
            if (status > 1 && !failed) failed = FAILED_STATUS;
            if (failed) {
                run[5] = k;
                run[6] = i;
                run[7] = status;
                run[9] = failed;
                return;
            }
        }
        if (run[8]) {
            run[5] = k + 1;
            return;
        }
    }
}
