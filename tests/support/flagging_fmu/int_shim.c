/* A shim that gives the FMI 3.0 co-simulation plant's Int32 parameter noise_seed the
 * other FMI 3.0 integer types: the tests' way to check that a master sets an Int8 ...
 * UInt64 parameter through the function of its type, which the project's own FMUs,
 * with Int32 only, never need.
 *
 * As in flag_shim.c, the shim is the FMU's binary and the real one (the built-in
 * CmmPlant) sits beside it under its own name (REAL_BINARY): every fmi3 symbol but the
 * ones defined here is the real binary's. fmi3Set<Type> and fmi3Get<Type> for the seven
 * integer types other than Int32 convert each value and forward it to the real
 * fmi3SetInt32 / fmi3GetInt32; a value outside the Int32 range is an fmi3Error.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "fmi3Functions.h"

#ifndef REAL_BINARY
#error "REAL_BINARY must be the file name of the real binary, beside the shim"
#endif

#include "real_library.h"

#define MAX_VALUES 16

typedef fmi3Status SetInt32(fmi3Instance, const fmi3ValueReference[], size_t, const fmi3Int32[], size_t);
typedef fmi3Status GetInt32(fmi3Instance, const fmi3ValueReference[], size_t, fmi3Int32[], size_t);

static void *real_function(const char *name) {
    void *library = real_library();
    return library ? dlsym(library, name) : NULL;
}

#define FORWARD_INTEGER(type, set, get)                                                                        \
    fmi3Status set(fmi3Instance instance, const fmi3ValueReference valueReferences[],                         \
                   size_t nValueReferences, const type values[], size_t nValues) {                             \
        SetInt32 *real = (SetInt32 *)real_function("fmi3SetInt32");                                            \
        fmi3Int32 converted[MAX_VALUES];                                                                       \
        size_t i;                                                                                              \
        if (real == NULL || nValues > MAX_VALUES) return fmi3Fatal;                                            \
        for (i = 0; i < nValues; i++) {                                                                        \
            if ((double)values[i] < (double)INT32_MIN || (double)values[i] > (double)INT32_MAX)                \
                return fmi3Error;                                                                              \
            converted[i] = (fmi3Int32)values[i];                                                               \
        }                                                                                                      \
        return real(instance, valueReferences, nValueReferences, converted, nValues);                          \
    }                                                                                                          \
    fmi3Status get(fmi3Instance instance, const fmi3ValueReference valueReferences[],                         \
                   size_t nValueReferences, type values[], size_t nValues) {                                   \
        GetInt32 *real = (GetInt32 *)real_function("fmi3GetInt32");                                            \
        fmi3Int32 read[MAX_VALUES];                                                                            \
        fmi3Status status;                                                                                     \
        size_t i;                                                                                              \
        if (real == NULL || nValues > MAX_VALUES) return fmi3Fatal;                                            \
        status = real(instance, valueReferences, nValueReferences, read, nValues);                             \
        for (i = 0; i < nValues; i++) values[i] = (type)read[i];                                               \
        return status;                                                                                         \
    }

FORWARD_INTEGER(fmi3Int8, fmi3SetInt8, fmi3GetInt8)
FORWARD_INTEGER(fmi3UInt8, fmi3SetUInt8, fmi3GetUInt8)
FORWARD_INTEGER(fmi3Int16, fmi3SetInt16, fmi3GetInt16)
FORWARD_INTEGER(fmi3UInt16, fmi3SetUInt16, fmi3GetUInt16)
FORWARD_INTEGER(fmi3UInt32, fmi3SetUInt32, fmi3GetUInt32)
FORWARD_INTEGER(fmi3Int64, fmi3SetInt64, fmi3GetInt64)
FORWARD_INTEGER(fmi3UInt64, fmi3SetUInt64, fmi3GetUInt64)
