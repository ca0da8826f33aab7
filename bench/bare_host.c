/* A bare FMI 2 co-simulation host: the physical limit decosim's native engine is measured against.
 *
 * Usage: bare_host PLAN_FILE N_STEPS
 *
 * The plan file (written by bench/bench_limit.py from decosim's own RunPlan) is
 * whitespace-separated tokens:
 *
 *   n_table h t0 jacobi n_units size
 *   per unit: kind (0 FMU, 1 record, 2 law)
 *     FMU:    so_path guid resource_uri model_identifier
 *             n_par   {type(0 Real, 1 Integer, 2 Boolean) vr value}
 *             n_in    {vr src factor offset scale fresh}
 *             interpolates feedthrough
 *             n_out   {vr slot}
 *     record: slot n_values {value}          (value after j steps)
 *     law:    so_path output_symbol update_symbol sz_arg sz_res sz_iw sz_w
 *             n_x n_xc n_p out_start n_out continuous feedthrough
 *             n_in {src factor offset position}
 *             {x0} {xc0} {p}                   (inputs, state and parameters at t0)
 *   n_visits {unit sets}   n_held {unit}   n_refresh {unit}   n_order {unit}
 *
 * The loop makes the FMI calls decosim's engines make at every communication
 * point, in the same order (resolution visits, held and refreshed inputs, then
 * every unit stepped in the plan's step order, Gauss-Seidel or Jacobi), with
 * nothing else; a law (a controller or observer) is the C that CasADi generated
 * for it, the shared object decosim's native engine calls, evaluated as the
 * kernel evaluates it (outputs when its inputs or state changed, the update at
 * its step): no recording, no faults, no supervision, no status or
 * finiteness checks inside the loop. It prints the loop's wall time
 * (CLOCK_MONOTONIC) and CPU time (CLOCK_PROCESS_CPUTIME_ID), the sum of the
 * value buffer and its values (the outputs at the last point, resolved as
 * decosim resolves it before recording it, to check the host against decosim).
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

/* CasADi's generated entry point (casadi_real = double, casadi_int = long long) */
typedef int (*law_fn_t)(const double **arg, double **res, long long *iw, double *w, int mem);

typedef struct {
    int kind;
    int cont; /* continuous outputs: FMUs; a law's inputs are set while resolving */
    fmi2Component comp;
    fmi2DoStepTYPE *do_step;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealInputDerivativesTYPE *set_der;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    int n_in, n_out, interp, ft;
    fmi2ValueReference *in_vr, *out_vr;
    long *src, *out_slot;
    double *fac, *ofs, *scale, *in, *der, *out;
    int *fresh;
    fmi2Integer *order;
    long slot; /* record, law: the first output's buffer slot */
    double *table;
    /* law: y = output(t, xc, x, p), xc <- update(t, h, xc, x, p) */
    law_fn_t out_fn, upd_fn;
    const double **arg;
    double **res;
    long long *iw;
    double *w, *x, *xc, *xn, *lp, ut;
    long *pos;
    int n_xc, dirty;
} unit_t;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env, (void)name, (void)status, (void)category, (void)message;
}

static void die(const char *what)
{
    fprintf(stderr, "bare_host: %s\n", what);
    exit(2);
}

static void *sym(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) die(name);
    return f;
}

static double *b_k, *b_prev;

static void gather(unit_t *u, const double *buf)
{
    for (int i = 0; i < u->n_in; i++) u->in[i] = buf[u->src[i]] * u->fac[i] + u->ofs[i];
}

static void set_inputs(unit_t *u)
{
    if (u->kind == 2) {
        for (int i = 0; i < u->n_in; i++) u->x[u->pos[i]] = u->in[i];
        u->dirty = 1;
    } else if (u->n_in) {
        u->set_real(u->comp, u->in_vr, (size_t)u->n_in, u->in);
    }
}

static void set_slopes(unit_t *u, const double *buf, long k)
{
    for (int i = 0; i < u->n_in; i++) {
        long j = u->src[i];
        double ahead = u->fresh[i] ? buf[j] : b_k[j];
        double behind = u->fresh[i] ? b_k[j] : (k > 0 ? b_prev[j] : b_k[j]);
        u->der[i] = (ahead - behind) * u->scale[i];
    }
    if (u->n_in) u->set_der(u->comp, u->in_vr, (size_t)u->n_in, u->order, u->der);
}

static void get_outputs(unit_t *u, double *buf, long k)
{
    if (u->kind == 1) {
        buf[u->slot] = u->table[k];
        return;
    }
    if (u->kind == 2) {
        if (!u->dirty) return; /* the outputs are still in the buffer */
        u->dirty = 0;
        u->arg[0] = &u->ut;
        u->arg[1] = u->xc;
        u->arg[2] = u->x;
        u->arg[3] = u->lp;
        u->res[0] = buf + u->slot;
        u->out_fn(u->arg, u->res, u->iw, u->w, 0);
        return;
    }
    u->get_real(u->comp, u->out_vr, (size_t)u->n_out, u->out);
    for (int i = 0; i < u->n_out; i++) buf[u->out_slot[i]] = u->out[i];
}

static void do_step(unit_t *u, double t, double h)
{
    if (u->kind == 0) {
        u->do_step(u->comp, t, h, fmi2True);
    } else if (u->kind == 2) {
        double tt = t, hh = h;
        u->arg[0] = &tt;
        u->arg[1] = &hh;
        u->arg[2] = u->xc;
        u->arg[3] = u->x;
        u->arg[4] = u->lp;
        u->res[0] = u->xn;
        u->upd_fn(u->arg, u->res, u->iw, u->w, 0);
        memcpy(u->xc, u->xn, (size_t)u->n_xc * sizeof(double));
        u->ut = t + h;
        u->dirty = 1;
    }
}

static long read_long(FILE *f)
{
    long v;
    if (fscanf(f, "%ld", &v) != 1) die("plan file: expected an integer");
    return v;
}

static double read_double(FILE *f)
{
    double v;
    if (fscanf(f, "%lf", &v) != 1) die("plan file: expected a number");
    return v;
}

static void read_word(FILE *f, char *out, size_t n)
{
    char fmt[32];
    snprintf(fmt, sizeof fmt, "%%%zus", n - 1);
    if (fscanf(f, fmt, out) != 1) die("plan file: expected a word");
}

static long *read_list(FILE *f, long *n)
{
    *n = read_long(f);
    long *v = calloc((size_t)(*n > 0 ? *n : 1), sizeof(long));
    for (long i = 0; i < *n; i++) v[i] = read_long(f);
    return v;
}

static void load_fmu(FILE *f, unit_t *u, int index, double t0, double stop)
{
    static char so[4096], guid[512], uri[4096], mid[512];
    static const fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    read_word(f, so, sizeof so);
    read_word(f, guid, sizeof guid);
    read_word(f, uri, sizeof uri);
    read_word(f, mid, sizeof mid);
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die(dlerror());
    fmi2InstantiateTYPE *inst = sym(lib, "fmi2Instantiate");
    u->do_step = sym(lib, "fmi2DoStep");
    u->set_real = sym(lib, "fmi2SetReal");
    u->get_real = sym(lib, "fmi2GetReal");
    u->set_der = sym(lib, "fmi2SetRealInputDerivatives");
    u->terminate = sym(lib, "fmi2Terminate");
    u->free_instance = sym(lib, "fmi2FreeInstance");
    fmi2SetIntegerTYPE *set_int = sym(lib, "fmi2SetInteger");
    fmi2SetBooleanTYPE *set_bool = sym(lib, "fmi2SetBoolean");
    char name[64];
    snprintf(name, sizeof name, "bare%d", index);
    u->comp = inst(name, fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2False);
    if (!u->comp) die("fmi2Instantiate failed");
    fmi2SetupExperimentTYPE *setup = sym(lib, "fmi2SetupExperiment");
    if (setup(u->comp, fmi2False, 0.0, t0, fmi2True, stop) > fmi2Warning) die("fmi2SetupExperiment failed");
    long n_par = read_long(f);
    for (long i = 0; i < n_par; i++) {
        long type = read_long(f);
        fmi2ValueReference vr = (fmi2ValueReference)read_long(f);
        double value = read_double(f);
        fmi2Status st;
        if (type == 0) {
            st = u->set_real(u->comp, &vr, 1, &value);
        } else if (type == 1) {
            fmi2Integer iv = (fmi2Integer)value;
            st = set_int(u->comp, &vr, 1, &iv);
        } else {
            fmi2Boolean bv = value != 0.0;
            st = set_bool(u->comp, &vr, 1, &bv);
        }
        if (st > fmi2Warning) die("setting a parameter failed");
    }
    u->n_in = (int)read_long(f);
    size_t m = (size_t)(u->n_in > 0 ? u->n_in : 1);
    u->in_vr = calloc(m, sizeof *u->in_vr);
    u->src = calloc(m, sizeof *u->src);
    u->fac = calloc(m, sizeof(double));
    u->ofs = calloc(m, sizeof(double));
    u->scale = calloc(m, sizeof(double));
    u->in = calloc(m, sizeof(double));
    u->der = calloc(m, sizeof(double));
    u->fresh = calloc(m, sizeof(int));
    u->order = calloc(m, sizeof(fmi2Integer));
    for (int i = 0; i < u->n_in; i++) {
        u->in_vr[i] = (fmi2ValueReference)read_long(f);
        u->src[i] = read_long(f);
        u->fac[i] = read_double(f);
        u->ofs[i] = read_double(f);
        u->scale[i] = read_double(f);
        u->fresh[i] = (int)read_long(f);
        u->order[i] = 1;
    }
    u->interp = (int)read_long(f);
    u->ft = (int)read_long(f);
    u->n_out = (int)read_long(f);
    m = (size_t)(u->n_out > 0 ? u->n_out : 1);
    u->out_vr = calloc(m, sizeof *u->out_vr);
    u->out_slot = calloc(m, sizeof *u->out_slot);
    u->out = calloc(m, sizeof(double));
    for (int i = 0; i < u->n_out; i++) {
        u->out_vr[i] = (fmi2ValueReference)read_long(f);
        u->out_slot[i] = read_long(f);
    }
    fmi2EnterInitializationModeTYPE *enter = sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_ = sym(lib, "fmi2ExitInitializationMode");
    if (enter(u->comp) > fmi2Warning || exit_(u->comp) > fmi2Warning) die("initialisation failed");
}

static double *read_doubles(FILE *f, long n)
{
    double *v = calloc((size_t)(n > 0 ? n : 1), sizeof(double));
    for (long i = 0; i < n; i++) v[i] = read_double(f);
    return v;
}

static void load_law(FILE *f, unit_t *u, double t0)
{
    static char so[4096], out_name[512], upd_name[512];
    read_word(f, so, sizeof so);
    read_word(f, out_name, sizeof out_name);
    read_word(f, upd_name, sizeof upd_name);
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die(dlerror());
    u->out_fn = (law_fn_t)sym(lib, out_name);
    u->upd_fn = (law_fn_t)sym(lib, upd_name);
    long sz_arg = read_long(f), sz_res = read_long(f), sz_iw = read_long(f), sz_w = read_long(f);
    u->arg = calloc((size_t)sz_arg, sizeof(double *));
    u->res = calloc((size_t)sz_res, sizeof(double *));
    u->iw = calloc((size_t)sz_iw, sizeof(long long));
    u->w = calloc((size_t)sz_w, sizeof(double));
    long n_x = read_long(f), n_xc = read_long(f), n_p = read_long(f);
    u->slot = read_long(f);
    u->n_out = (int)read_long(f);
    u->cont = (int)read_long(f);
    u->ft = (int)read_long(f);
    u->n_in = (int)read_long(f);
    size_t m = (size_t)(u->n_in > 0 ? u->n_in : 1);
    u->src = calloc(m, sizeof *u->src);
    u->fac = calloc(m, sizeof(double));
    u->ofs = calloc(m, sizeof(double));
    u->in = calloc(m, sizeof(double));
    u->pos = calloc(m, sizeof *u->pos);
    for (int i = 0; i < u->n_in; i++) {
        u->src[i] = read_long(f);
        u->fac[i] = read_double(f);
        u->ofs[i] = read_double(f);
        u->pos[i] = read_long(f);
    }
    u->x = read_doubles(f, n_x);
    u->xc = read_doubles(f, n_xc);
    u->xn = calloc((size_t)(n_xc > 0 ? n_xc : 1), sizeof(double));
    u->lp = read_doubles(f, n_p);
    u->n_xc = (int)n_xc;
    u->ut = t0;
    u->dirty = 1;
}

static long n_visits, n_held, n_refresh, *visit_unit, *held, *refresh;
static int *visit_sets;

/* the signals at t_k: the resolution visits, then the held and refreshed inputs */
static void resolve(unit_t *units, double *buf, long k, int jacobi)
{
    for (long v = 0; v < n_visits; v++) {
        unit_t *u = &units[visit_unit[v]];
        if (visit_sets[v]) {
            gather(u, buf);
            set_inputs(u);
        }
        get_outputs(u, buf, k);
    }
    for (long j = 0; j < n_held; j++) gather(&units[held[j]], buf);
    for (long j = 0; j < n_refresh; j++) {
        unit_t *u = &units[refresh[j]];
        gather(u, buf);
        if (jacobi || !u->cont || u->interp) set_inputs(u);
    }
}

int main(int argc, char **argv)
{
    if (argc != 3) die("usage: bare_host PLAN_FILE N_STEPS");
    FILE *f = fopen(argv[1], "r");
    if (!f) die("cannot open the plan file");
    long n_steps = atol(argv[2]);
    long n_table = read_long(f);
    double h = read_double(f), t0 = read_double(f);
    int jacobi = (int)read_long(f);
    long n_units = read_long(f), size = read_long(f);
    if (n_steps < 1 || n_steps >= n_table) die("N_STEPS must be 1 ... n_table - 1");
    unit_t *units = calloc((size_t)n_units, sizeof(unit_t));
    for (long i = 0; i < n_units; i++) {
        unit_t *u = &units[i];
        u->kind = (int)read_long(f);
        if (u->kind == 0) {
            load_fmu(f, u, (int)i, t0, t0 + (double)n_steps * h);
            u->cont = 1;
        } else if (u->kind == 2) {
            load_law(f, u, t0);
        } else {
            u->slot = read_long(f);
            long n = read_long(f);
            u->table = calloc((size_t)n, sizeof(double));
            for (long j = 0; j < n; j++) u->table[j] = read_double(f);
        }
    }
    n_visits = read_long(f);
    visit_unit = calloc((size_t)(n_visits > 0 ? n_visits : 1), sizeof(long));
    visit_sets = calloc((size_t)(n_visits > 0 ? n_visits : 1), sizeof(int));
    for (long v = 0; v < n_visits; v++) {
        visit_unit[v] = read_long(f);
        visit_sets[v] = (int)read_long(f);
    }
    long n_order;
    held = read_list(f, &n_held);
    refresh = read_list(f, &n_refresh);
    long *order = read_list(f, &n_order);
    fclose(f);

    double *buf = calloc((size_t)size, sizeof(double));
    b_k = calloc((size_t)size, sizeof(double));
    b_prev = calloc((size_t)size, sizeof(double));
    for (long i = 0; i < n_units; i++)
        if (units[i].kind == 0) get_outputs(&units[i], buf, 0);

    struct timespec a, b, ca, cb;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ca);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long k = 0; k < n_steps; k++) {
        double t = t0 + (double)k * h;
        /* 1. resolve the signals at t_k */
        resolve(units, buf, k, jacobi);
        double *older = b_prev;
        b_prev = b_k;
        b_k = older;
        memcpy(b_k, buf, (size_t)size * sizeof(double));
        /* 2. step */
        if (jacobi) {
            for (long s = 0; s < n_order; s++) {
                unit_t *u = &units[order[s]];
                if (u->kind == 1) continue;
                if (!u->ft) set_inputs(u);
                if (u->interp) set_slopes(u, buf, k);
            }
            for (long s = 0; s < n_order; s++) do_step(&units[order[s]], t, h);
            for (long s = 0; s < n_order; s++) get_outputs(&units[order[s]], buf, k + 1);
        } else {
            for (long s = 0; s < n_order; s++) {
                unit_t *u = &units[order[s]];
                if (u->kind == 1) { /* a record steps to its value at t_k+1 */
                    get_outputs(u, buf, k + 1);
                    continue;
                }
                if (!u->cont || u->interp) {
                    if (!u->ft) set_inputs(u);
                    if (u->interp) set_slopes(u, buf, k);
                } else {
                    gather(u, buf);
                    set_inputs(u);
                }
                do_step(u, t, h);
                get_outputs(u, buf, k + 1);
            }
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &cb);
    resolve(units, buf, n_steps, jacobi); /* the signals at the last point, as decosim records them */
    double sum = 0.0;
    for (long j = 0; j < size; j++) sum += buf[j];
    printf("loop_s %.9f\nchecksum %.17g\n", (double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec),
           sum);
    printf("loop_cpu_s %.9f\n", (double)(cb.tv_sec - ca.tv_sec) + 1e-9 * (double)(cb.tv_nsec - ca.tv_nsec));
    printf("values");
    for (long j = 0; j < size; j++) printf(" %.17g", buf[j]);
    printf("\n");
    for (long i = 0; i < n_units; i++) {
        if (units[i].kind != 0) continue;
        units[i].terminate(units[i].comp);
        units[i].free_instance(units[i].comp);
    }
    return 0;
}
