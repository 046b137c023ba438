/* The FMI 2.0 glue built for model exchange. FMI 2.0 cannot declare a preprocessor
 * definition for the sources an archive ships (FMI 3.0's buildDescription.xml can), so
 * this unit defines it and includes the glue: compiling the files the model-exchange
 * description lists (this one and model.c) builds the same binary as fmus/build.py. */
#define CMMVIB_INTERFACE_ME
#include "fmi2Functions.c"
