/*
 * decosim FMI 2.0 Co-Simulation framework: the interface between the shared
 * framework (fw_fmi2.c) and the per-model generated code.
 *
 * Per model, decosim.fmus.build generates
 *   fw_model_config.h   sizes, MODEL_GUID, the CasADi work sizes;
 *   fw_model_vars.c     the value-reference table fw_vars[] and fw_model_rhs();
 *   <Model>_rhs.c       the CasADi C code of (t, x, u, p) -> (dx, y).
 * The value-reference table and modelDescription.xml are written from the
 * same variable list, so they cannot disagree.
 */
#ifndef FW_MODEL_H
#define FW_MODEL_H

#include <math.h> /* INFINITY: the bound of a side with no declared min or max */

#include "fw_model_config.h"

/* Arrays of length n that may be empty. */
#define FW_DIM(n) ((n) > 0 ? (n) : 1)

typedef enum { FW_REAL = 0, FW_INTEGER = 1 } fw_type_t;

/* What a variable is; decides where it is stored and when it may be set. */
typedef enum {
    FW_STATE = 0,      /* continuous state, an output with initial="exact"   -> x[index]  */
    FW_OUTPUT = 1,     /* computed output (initial="calculated")             -> y[index]  */
    FW_DERIVATIVE = 2, /* state derivative (local, calculated)              -> dx[index] */
    FW_INPUT = 3,      /* input, held constant over a communication step    -> u[index]  */
    FW_PARAMETER = 4,  /* fixed parameter (Real or Integer, stored as double) -> p[index] */
    FW_MAX_STEP = 5    /* framework parameter: largest RK4 sub-step          -> max_step  */
} fw_kind_t;

typedef struct {
    const char *name;
    fw_type_t type;
    fw_kind_t kind;
    int index;
    double start;
    double min; /* declared bounds (inclusive), -INFINITY / INFINITY if not declared; */
    double max; /* fmi2SetReal/fmi2SetInteger refuse a value outside them */
} fw_var_t;

/* entry i describes value reference i */
extern const fw_var_t fw_vars[MODEL_NVARS];

/*
 * Evaluate the model: arg = {&t, x, u, p}, res = {dx, y}; a NULL res entry is
 * not computed. Returns 0 on success. Uses only the work arrays passed in.
 */
int fw_model_rhs(const double **arg, double **res, int *iw, double *w);

/*
 * The Jacobian d(dx, y)/d(x, u) at arg = {&t, x, u, p}: res = {J}, J dense,
 * column-major, (NX + NY) rows and (NX + NU) columns. Returns 0 on success.
 */
int fw_model_jac(const double **arg, double **res, int *iw, double *w);

#endif
