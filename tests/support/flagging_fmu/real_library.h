/* What both flagging shims share: the lookup of the real binary they forward to.
 * Included once by flag_shim.c and me_flag_shim.c, after REAL_BINARY is checked. */
#ifndef CMMVIB_REAL_LIBRARY_H
#define CMMVIB_REAL_LIBRARY_H

#include <dlfcn.h>
#include <stddef.h>
#include <string.h>

/* The real binary, by absolute path: REAL_BINARY (a name unique to this build) in the
 * shim's own folder. It is already loaded, as the shim's dependency, so dlopen returns
 * it; looking the functions up there, and not with RTLD_NEXT, cannot reach another
 * FMU's functions. */
static void *real_library(void) {
    static void *library = NULL;
    if (library == NULL) {
        Dl_info info;
        char path[4096];
        const char *slash;
        size_t folder;
        if (!dladdr((void *)&real_library, &info) || info.dli_fname == NULL) return NULL;
        slash = strrchr(info.dli_fname, '/');
        folder = slash == NULL ? 0 : (size_t)(slash - info.dli_fname) + 1;
        if (folder + strlen(REAL_BINARY) + 1 > sizeof path) return NULL;
        memcpy(path, info.dli_fname, folder);
        strcpy(path + folder, REAL_BINARY);
        library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    }
    return library;
}

#endif
