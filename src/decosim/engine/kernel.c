/* decosim native engine: the inner loop of decosim.engine.python.run in C.
 *
 * The plan (units, visits, faults, buffers) is built by decosim/engine/native.py
 * and mirrors the Python engine step for step: the same FMI calls in the same
 * order with the same values, and the same floating-point operations in the
 * same order for gathers (factor, offset, faults) and slopes. Controllers and
 * observers are symbolic laws: the kernel calls the C that CasADi generated
 * from the law's own output/update Functions (compiled separately, passed as
 * function pointers), so no unit's semantics is written here. Compile with
 * -ffp-contract=off so no multiply-add is fused.
 *
 * The kernel runs in chunks of communication steps (decosim_run); every state
 * it needs across chunks lives in the plan (buffers, record indices, law
 * states and times, stuck values).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

enum { KIND_FMU = 0, KIND_RECORD = 1, KIND_LAW = 2 };
/* fault kind codes: decosim.faults.FAULT_KINDS, given as -DFAULT_<KIND>=<code> (engine/native.py) */
#if !defined(FAULT_STEP) || !defined(FAULT_STUCK) || !defined(FAULT_NOISE) || !defined(FAULT_SATURATE) \
    || !defined(FAULT_BIAS) || !defined(FAULT_DRIFT) || !defined(FAULT_LOSS) || !defined(FAULT_DELAY) \
    || !defined(FAULT_JITTER) || !defined(FAULT_PACKET_LOSS) || !defined(FAULT_LINK_DOWN)
#error "compile with the fault codes of decosim.faults.FAULT_KINDS (decosim.faults.c_defines())"
#endif
enum { ERR_NONE = 0, ERR_SETREAL = 1, ERR_GETREAL = 2, ERR_DOSTEP = 3, ERR_SETDER = 4, ERR_NONFINITE = 5, ERR_LAW = 6 };
/* FMUs with Integer/Boolean ports (unit_t.typed) */
enum { ERR_SETINT = 7, ERR_GETINT = 8, ERR_SETBOOL = 9, ERR_GETBOOL = 10 };

/* CasADi's generated entry point: int f(const casadi_real** arg, casadi_real** res,
 * casadi_int* iw, casadi_real* w, int mem), casadi_real = double, casadi_int = long long. */
typedef int (*law_fn_t)(const double **arg, double **res, long long *iw, double *w, int mem);

typedef struct {
    int32_t kind;
    int32_t in_start, in_n, out_start, out_n;
    int32_t ft;         /* has feedthrough and connected inputs (plan[7]) */
    int32_t continuous; /* continuous_outputs */
    int32_t n_faults;
    const int32_t *faults;   /* fault indices, applied in this order */
    const int64_t *src;      /* in_n buffer indices of the sources */
    const double *fac;       /* in_n or NULL */
    const double *ofs;       /* in_n or NULL */
    const double *scale;     /* in_n or NULL: no interpolation */
    const uint8_t *newflag;  /* in_n: source already stepped (Gauss-Seidel) */
    double *der;             /* in_n scratch: input derivatives */
    /* FMU */
    fmi2Component comp;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2SetRealInputDerivativesTYPE *set_der;
    const fmi2ValueReference *in_vr, *out_vr;
    const fmi2Integer *der_order;
    /* record: table[j] = value after j steps */
    const double *table;
    int64_t rec_k;
    /* symbolic law: y = output(t, xc, x, p), xc <- update(t, h, xc, x, p) */
    int32_t n_xc;
    const int64_t *pos; /* in_n positions of the bound inputs in x */
    double *x;          /* the law's input vector (the unit's own buffer) */
    double *xc;         /* the law's state (the unit's own buffer), n_xc */
    double *xn;         /* n_xc scratch: the next state */
    const double *lp;   /* the law's parameters */
    law_fn_t out_fn, upd_fn;
    const double **arg; /* CasADi work vectors, sized for both functions */
    double **res;
    long long *iw;
    double *w;
    double ut;     /* the unit's time: t0, then t + h after each step from t */
    int32_t dirty; /* inputs or state changed since the outputs were last computed */
    /* FMU with Integer/Boolean ports (typed = 1): every type gets one Get/Set call
     * (Real, then Integer, then Boolean, as FmuUnit); in_vr/out_vr/der_order are the
     * Real ports' then, in_pr... the positions of each type's ports among the bound
     * inputs / the outputs. Integers travel as doubles (rounded half to even, as
     * Python's round), Booleans as 0.0 / 1.0 (any non-zero input is true). */
    int32_t typed;
    int32_t in_nr, in_ni, in_nb, out_nr, out_ni, out_nb;
    const int32_t *in_pr, *in_pi, *in_pb, *out_pr, *out_pi, *out_pb;
    const fmi2ValueReference *in_vri, *in_vrb, *out_vri, *out_vrb;
    fmi2SetIntegerTYPE *set_int;
    fmi2GetIntegerTYPE *get_int;
    fmi2SetBooleanTYPE *set_bool;
    fmi2GetBooleanTYPE *get_bool;
    double *rs;      /* scratch: max(in_nr, out_nr) Reals */
    fmi2Integer *is; /* scratch: max(in_ni, out_ni) */
    fmi2Boolean *bs; /* scratch: max(in_nb, out_nb) */
} unit_t;

typedef struct {
    int32_t kind;
    int64_t slot;
    double K;
    double start, stop;  /* active while start <= t + 1e-12 and t < stop - 1e-12 */
    const double *noise; /* random kinds: draws of the points noise_k0 ... of this call */
    int64_t noise_k0;
    int32_t held_set;
    double held;
    double low, high; /* saturate only: the command range */
    double a;         /* bias: offset; drift: rate */
    int32_t hold;     /* loss, link_down, packet_loss: hold the last value (else 0) */
    int32_t memory;   /* delay and holding kinds: remember past points */
    int64_t lag;      /* delay: steps */
    int64_t ring_n;   /* memory: points kept (the longest delay + 1) */
    int64_t per;      /* memory: values kept per point (the input's gathers per point) */
    int64_t cur_k;    /* memory: the point in progress (-1: none yet) */
    int64_t j;        /* memory: gathers of point cur_k so far */
    int32_t first;    /* memory: cur_k is the first point */
    double *ring;     /* memory: ring[(k % ring_n) * per + j] = received at gather j of point k */
    double *cur;      /* memory: per values delivered at cur_k */
    double *prev;     /* memory: per values delivered at the point before cur_k */
} fault_t;

/* The heartbeat a supervisor reads (decosim.heartbeat.Beat: keep both in step): the unit
 * and FMI call in progress (call 0: none), a sequence number that grows at every call,
 * and the communication point. Plain stores: no system call per step. */
typedef struct {
    int64_t seq;
    int64_t step;
    double time;
    int32_t unit;
    int32_t call;
    int32_t stop;
    int32_t phase;
} heartbeat_t;

typedef struct {
    int32_t n_units;
    unit_t *units;
    int32_t n_visits;
    const int32_t *visit_unit;
    const uint8_t *visit_sets;
    int32_t n_held;
    const int32_t *held;
    int32_t n_refresh;
    const int32_t *refresh; /* feedthrough units set again after the visits */
    int32_t n_step;
    const int32_t *step_order;
    int32_t jacobi;
    int32_t n_faults;
    fault_t *faults;
    int64_t size;
    double *buf, *b_k, *b_prev;
    int32_t n_rec;
    const int64_t *rec_idx;
    double *rec;       /* the record block: rows of this call, from row 0 */
    int64_t rec_every; /* record k % rec_every == 0 */
    int64_t rec_n;     /* rows written into rec by this call */
    double t0, h;
    int64_t n_steps;
    /* progress and errors */
    int64_t k;
    int32_t done;
    int32_t err_code, err_unit, err_status;
    int64_t err_slot; /* ERR_NONFINITE: first non-finite buffer index */
    int64_t err_step; /* ERR_NONFINITE: the communication point of that value */
    volatile heartbeat_t *hb; /* never NULL (a private one when nobody supervises) */
} plan_t;

static inline void beat_on(plan_t *p, int32_t idx, int32_t code)
{
    volatile heartbeat_t *b = p->hb;
    b->unit = idx;
    b->call = code;
    b->seq += 1;
}

static double remembering(fault_t *f, int64_t k, double t, double v)
{ /* the delay and holding kinds: decosim.faults.Manipulator._remembering, step for step */
    if (k != f->cur_k) {
        if (f->cur_k >= 0) memcpy(f->prev, f->cur, (size_t)f->per * sizeof(double));
        f->first = f->cur_k < 0;
        f->cur_k = k;
        f->j = 0;
    }
    int64_t j = f->j < f->per ? f->j : f->per - 1;
    f->j += 1;
    if (f->first) f->prev[j] = v;
    f->ring[(k % f->ring_n) * f->per + j] = v;
    double out = v;
    if (f->start <= t + 1e-12 && t < f->stop - 1e-12) {
        switch (f->kind) {
        case FAULT_DELAY:
            out = f->ring[((k >= f->lag ? k - f->lag : 0) % f->ring_n) * f->per + j];
            break;
        case FAULT_JITTER: {
            int64_t d = (int64_t)f->noise[k - f->noise_k0];
            out = f->ring[((k >= d ? k - d : 0) % f->ring_n) * f->per + j];
            break;
        }
        case FAULT_PACKET_LOSS:
            if (f->noise[k - f->noise_k0] != 0.0) out = f->hold ? f->prev[j] : 0.0;
            break;
        default: /* FAULT_LOSS, FAULT_LINK_DOWN */
            out = f->hold ? f->prev[j] : 0.0;
            break;
        }
    }
    f->cur[j] = out;
    return out;
}

static double manipulate(fault_t *f, int64_t k, double t, double v)
{
    if (f->memory) return remembering(f, k, t, v);
    if (!(f->start <= t + 1e-12 && t < f->stop - 1e-12)) return v;
    switch (f->kind) {
    case FAULT_STEP:
        return (1.0 - f->K) * v;
    case FAULT_STUCK:
        if (!f->held_set) {
            f->held_set = 1;
            f->held = v;
        }
        return f->held;
    case FAULT_NOISE:
        return f->noise[k - f->noise_k0];
    case FAULT_SATURATE: /* as decosim.faults.Manipulator: NaN passes through */
        return v < f->low ? f->low : (v > f->high ? f->high : v);
    case FAULT_BIAS:
        return v + f->a;
    case FAULT_DRIFT:
        return v + f->a * (t - f->start);
    default:
        return v;
    }
}

static void gather(plan_t *p, unit_t *u, int64_t k, double t)
{
    double *buf = p->buf;
    for (int32_t i = 0; i < u->in_n; i++) {
        double v = buf[u->src[i]];
        if (u->fac) v = v * u->fac[i];
        if (u->ofs) v = v + u->ofs[i];
        buf[u->in_start + i] = v;
    }
    for (int32_t j = 0; j < u->n_faults; j++) {
        fault_t *f = &p->faults[u->faults[j]];
        buf[f->slot] = manipulate(f, k, t, buf[f->slot]);
    }
}

#define FAIL(code, idx, st)          \
    do {                             \
        p->err_code = (code);        \
        p->err_unit = (idx);         \
        p->err_status = (int32_t)st; \
        return -1;                   \
    } while (0)

static int set_typed(plan_t *p, int32_t idx)
{
    unit_t *u = &p->units[idx];
    const double *v = p->buf + u->in_start;
    fmi2Status st;
    if (u->in_nr) {
        for (int32_t j = 0; j < u->in_nr; j++) u->rs[j] = v[u->in_pr[j]];
        beat_on(p, idx, ERR_SETREAL);
        st = u->set_real(u->comp, u->in_vr, (size_t)u->in_nr, u->rs);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_SETREAL, idx, st);
    }
    if (u->in_ni) {
        for (int32_t j = 0; j < u->in_ni; j++) u->is[j] = (fmi2Integer)nearbyint(v[u->in_pi[j]]);
        beat_on(p, idx, ERR_SETINT);
        st = u->set_int(u->comp, u->in_vri, (size_t)u->in_ni, u->is);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_SETINT, idx, st);
    }
    if (u->in_nb) {
        for (int32_t j = 0; j < u->in_nb; j++) u->bs[j] = v[u->in_pb[j]] != 0.0 ? fmi2True : fmi2False;
        beat_on(p, idx, ERR_SETBOOL);
        st = u->set_bool(u->comp, u->in_vrb, (size_t)u->in_nb, u->bs);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_SETBOOL, idx, st);
    }
    return 0;
}

static int get_typed(plan_t *p, int32_t idx)
{
    unit_t *u = &p->units[idx];
    double *y = p->buf + u->out_start;
    fmi2Status st;
    if (u->out_nr) {
        beat_on(p, idx, ERR_GETREAL);
        st = u->get_real(u->comp, u->out_vr, (size_t)u->out_nr, u->rs);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_GETREAL, idx, st);
        for (int32_t j = 0; j < u->out_nr; j++) y[u->out_pr[j]] = u->rs[j];
    }
    if (u->out_ni) {
        beat_on(p, idx, ERR_GETINT);
        st = u->get_int(u->comp, u->out_vri, (size_t)u->out_ni, u->is);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_GETINT, idx, st);
        for (int32_t j = 0; j < u->out_ni; j++) y[u->out_pi[j]] = (double)u->is[j];
    }
    if (u->out_nb) {
        beat_on(p, idx, ERR_GETBOOL);
        st = u->get_bool(u->comp, u->out_vrb, (size_t)u->out_nb, u->bs);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_GETBOOL, idx, st);
        for (int32_t j = 0; j < u->out_nb; j++) y[u->out_pb[j]] = u->bs[j] ? 1.0 : 0.0;
    }
    return 0;
}

static int set_inputs(plan_t *p, int32_t idx)
{
    unit_t *u = &p->units[idx];
    if (u->kind == KIND_FMU && u->typed) {
        if (u->in_n) return set_typed(p, idx);
    } else if (u->kind == KIND_FMU) {
        if (u->in_n) {
            beat_on(p, idx, ERR_SETREAL);
            fmi2Status st = u->set_real(u->comp, u->in_vr, (size_t)u->in_n, p->buf + u->in_start);
            p->hb->call = 0;
            if (st > fmi2Warning) FAIL(ERR_SETREAL, idx, st);
        }
    } else if (u->kind == KIND_LAW) {
        for (int32_t i = 0; i < u->in_n; i++) u->x[u->pos[i]] = p->buf[u->in_start + i];
        u->dirty = 1;
    }
    return 0;
}

/* dn, dn_prev: 0 on the fixed grid; else the ticks of this step and of the last one,
 * which divide the slopes of fresh and of extrapolated inputs (variable steps) */
static int set_slopes(plan_t *p, int32_t idx, int64_t k, double dn, double dn_prev)
{
    unit_t *u = &p->units[idx];
    if (!u->in_n) return 0;
    const double *buf = p->buf, *bk = p->b_k, *bp = p->b_prev;
    for (int32_t i = 0; i < u->in_n; i++) {
        int64_t j = u->src[i];
        double ahead = u->newflag[i] ? buf[j] : bk[j];
        double behind = u->newflag[i] ? bk[j] : (k > 0 ? bp[j] : bk[j]);
        u->der[i] = (ahead - behind) * u->scale[i];
        if (dn != 0.0) u->der[i] = u->der[i] / (u->newflag[i] ? dn : dn_prev);
    }
    if (u->typed) { /* derivatives of the Real inputs only */
        if (!u->in_nr) return 0;
        for (int32_t j = 0; j < u->in_nr; j++) u->rs[j] = u->der[u->in_pr[j]];
        beat_on(p, idx, ERR_SETDER);
        fmi2Status st = u->set_der(u->comp, u->in_vr, (size_t)u->in_nr, u->der_order, u->rs);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_SETDER, idx, st);
        return 0;
    }
    beat_on(p, idx, ERR_SETDER);
    fmi2Status st = u->set_der(u->comp, u->in_vr, (size_t)u->in_n, u->der_order, u->der);
    p->hb->call = 0;
    if (st > fmi2Warning) FAIL(ERR_SETDER, idx, st);
    return 0;
}

static int outputs_finite(plan_t *p, int32_t idx, int64_t step)
{
    unit_t *u = &p->units[idx];
    const double *y = p->buf + u->out_start;
    for (int32_t i = 0; i < u->out_n; i++) {
        if (!isfinite(y[i])) {
            p->err_code = ERR_NONFINITE;
            p->err_unit = idx;
            p->err_slot = u->out_start + i;
            p->err_step = step;
            return -1;
        }
    }
    return 0;
}

static int get_outputs(plan_t *p, int32_t idx)
{
    unit_t *u = &p->units[idx];
    double *y = p->buf + u->out_start;
    if (u->kind == KIND_FMU && u->typed) {
        return get_typed(p, idx);
    } else if (u->kind == KIND_FMU) {
        beat_on(p, idx, ERR_GETREAL);
        fmi2Status st = u->get_real(u->comp, u->out_vr, (size_t)u->out_n, y);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_GETREAL, idx, st);
    } else if (u->kind == KIND_RECORD) {
        y[0] = u->table[u->rec_k];
    } else if (u->dirty) { /* law: the outputs go straight into the value buffer; a clean
                            * law's outputs are still there (only get_outputs writes them) */
        u->dirty = 0;
        u->arg[0] = &u->ut;
        u->arg[1] = u->xc;
        u->arg[2] = u->x;
        u->arg[3] = u->lp;
        u->res[0] = y;
        if (u->out_fn(u->arg, u->res, u->iw, u->w, 0)) FAIL(ERR_LAW, idx, 0);
    }
    return 0;
}

static int do_step(plan_t *p, int32_t idx, double t, double h, int64_t n)
{
    unit_t *u = &p->units[idx];
    if (u->kind == KIND_FMU) {
        beat_on(p, idx, ERR_DOSTEP);
        fmi2Status st = u->do_step(u->comp, t, h, fmi2True);
        p->hb->call = 0;
        if (st > fmi2Warning) FAIL(ERR_DOSTEP, idx, st);
    } else if (u->kind == KIND_RECORD) {
        u->rec_k += n; /* n grid points (ticks) per step */
    } else { /* law */
        double tt = t, hh = h;
        u->arg[0] = &tt;
        u->arg[1] = &hh;
        u->arg[2] = u->xc;
        u->arg[3] = u->x;
        u->arg[4] = u->lp;
        u->res[0] = u->xn;
        if (u->upd_fn(u->arg, u->res, u->iw, u->w, 0)) FAIL(ERR_LAW, idx, 0);
        memcpy(u->xc, u->xn, (size_t)u->n_xc * sizeof(double));
        u->ut = t + h;
        u->dirty = 1;
    }
    return 0;
}

#define TRY(call)               \
    do {                        \
        if ((call) < 0) return -1; \
    } while (0)

/* 1. resolve the signals at t_k */
static inline int resolve(plan_t *p, int64_t k, double t)
{
    for (int32_t v = 0; v < p->n_visits; v++) {
        int32_t idx = p->visit_unit[v];
        if (p->visit_sets[v]) {
            gather(p, &p->units[idx], k, t);
            TRY(set_inputs(p, idx));
        }
        TRY(get_outputs(p, idx));
        TRY(outputs_finite(p, idx, k));
    }
    for (int32_t j = 0; j < p->n_held; j++) gather(p, &p->units[p->held[j]], k, t);
    for (int32_t j = 0; j < p->n_refresh; j++) {
        unit_t *u = &p->units[p->refresh[j]];
        gather(p, u, k, t);
        /* Gauss-Seidel gathers and sets continuous non-interpolating units before their step */
        if (p->jacobi || !u->continuous || u->scale) TRY(set_inputs(p, p->refresh[j]));
    }
    return 0;
}

/* 3. step every unit from t_k by h (n grid points; dn, dn_prev as set_slopes); k_next
 * is the index of the point reached (for the non-finite check) */
static inline int advance(plan_t *p, int64_t k, double t, double h, int64_t n, double dn, double dn_prev,
                          int64_t k_next)
{
    { /* the values at t_{k-1} and t_k for the slopes: rotate, then copy t_k once */
        double *older = p->b_prev;
        p->b_prev = p->b_k;
        p->b_k = older;
        memcpy(p->b_k, p->buf, (size_t)p->size * sizeof(double));
    }
    if (p->jacobi) {
        for (int32_t s = 0; s < p->n_step; s++) {
            int32_t idx = p->step_order[s];
            unit_t *u = &p->units[idx];
            if (!u->ft) TRY(set_inputs(p, idx));
            if (u->scale) TRY(set_slopes(p, idx, k, dn, dn_prev));
        }
        for (int32_t s = 0; s < p->n_step; s++) TRY(do_step(p, p->step_order[s], t, h, n));
        for (int32_t s = 0; s < p->n_step; s++) {
            TRY(get_outputs(p, p->step_order[s]));
            TRY(outputs_finite(p, p->step_order[s], k_next));
        }
    } else {
        for (int32_t s = 0; s < p->n_step; s++) {
            int32_t idx = p->step_order[s];
            unit_t *u = &p->units[idx];
            if (!u->continuous || u->scale) {
                if (!u->ft) TRY(set_inputs(p, idx));
                if (u->scale) TRY(set_slopes(p, idx, k, dn, dn_prev));
            } else {
                gather(p, u, k, t);
                TRY(set_inputs(p, idx));
            }
            TRY(do_step(p, idx, t, h, n));
            TRY(get_outputs(p, idx));
            TRY(outputs_finite(p, idx, k_next));
        }
    }
    return 0;
}

/* Run communication points p->k, p->k + 1, ... until k_stop (exclusive, after
 * the step) or the last point n_steps (then p->done = 1). Returns 0, or -1 on
 * an FMI error or a non-finite value (p->err_*; p->k is the step that failed). */
int decosim_run(plan_t *p, int64_t k_stop)
{
    int64_t k = p->k;
    double h = p->h;
    double *buf = p->buf;
    /* the next recorded point (every rec_every-th): one division per call, not per step */
    int64_t k_rec = k + (p->rec_every - k % p->rec_every) % p->rec_every;
    for (;;) {
        p->k = k;
        double t = p->t0 + (double)k * h;
        p->hb->step = k;
        p->hb->time = t;
        TRY(resolve(p, k, t));
        /* 2. record */
        if (k == k_rec) {
            double *row = p->rec + p->rec_n * (int64_t)p->n_rec;
            for (int32_t j = 0; j < p->n_rec; j++)
                if (p->rec_idx[j] >= 0) row[j] = buf[p->rec_idx[j]];
            p->rec_n += 1;
            k_rec += p->rec_every;
        }
        if (k == p->n_steps) {
            p->done = 1;
            return 0;
        }
        TRY(advance(p, k, t, h, 1, 0.0, 0.0, k + 1));
        k += 1;
        p->k = k;
        if (k >= k_stop) return 0;
    }
}

/* Variable communication steps (step = "auto"), one call each, the point chosen by the
 * caller: grid point m (tick index, t = t0 + m * p->h exactly as t_m), the step of n
 * ticks after one of n_prev (0 at the first). decosim_resolve resolves the signals at
 * t_m; decosim_advance then steps every unit from t_m to t_{m+n}. */
int decosim_resolve(plan_t *p, int64_t m)
{
    double t = p->t0 + (double)m * p->h;
    p->k = m;
    p->hb->step = m;
    p->hb->time = t;
    return resolve(p, m, t);
}

int decosim_advance(plan_t *p, int64_t m, int64_t n, int64_t n_prev)
{
    double t = p->t0 + (double)m * p->h;
    double h = (p->t0 + (double)(m + n) * p->h) - t;
    p->k = m;
    return advance(p, m, t, h, n, (double)n, (double)(n_prev > 0 ? n_prev : n), m + n);
}

/* Layout check for the Python mirror of the structs. */
int64_t decosim_sizes(int32_t which)
{
    switch (which) {
    case 0: return (int64_t)sizeof(unit_t);
    case 1: return (int64_t)sizeof(fault_t);
    case 2: return (int64_t)sizeof(plan_t);
    default: return -1;
    }
}
