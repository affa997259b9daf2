/* The closed loop plant + controller written directly in C: the physical limit of the
 * co-simulation for `python -m l1_pneumatic_cosim bench` (cosim/tools/bench.py builds and runs it).
 *
 * It dlopens the two FMU binaries and makes the master's fmi2 calls in the order of docs/model.md
 * section 4 at every communication point t_k = k*h:
 *     plant:      fmi2SetReal(F_ext = F(t_k)); fmi2GetReal(PLANT_OUT)
 *     controller: fmi2SetReal(CTRL_REF = the first n reference signals of t_k,
 *                             CTRL_MEAS = the values read from the plant that the controller
 *                             takes, PLANT_OUT[MEAS_INDEX[i]])
 *                 fmi2GetReal(CTRL_OUT)            (the first one is u)
 *     plant:      fmi2SetReal(u = u_k); fmi2GetReal(PLANT_REC) if any (what the master records
 *                 after u is set: the true position where the bench's sensor quantises y)
 *     then (k < N) fmi2DoStep(t_k, h, fmi2True) of the plant, then of the controller.
 * In bench sensing (docs/model.md section 2.8) the controller measures y, p_P and p_N only: the
 * plant's v and a are read (PLANT_OUT, as the master records them) but never set on the
 * controller, so MEAS_INDEX skips them; the plant's sensors (y_resolution, p_noise_std) and the
 * controller's `sensing` are parameters (--set).
 * The signals come from the one definition of the loop (l1_pneumatic_cosim.loop.Scenario, sampled by
 * cosim/tools/bench.py): --signals-file FILE holds N+1 rows of F_ext, y_ref, y_ref_d, y_ref_dd,
 * y_ref_ddd as raw doubles, so the calls are those of the master, value for value.
 * Each point is recorded into a preallocated matrix (t, F_ext, the four references, PLANT_OUT,
 * CTRL_OUT, PLANT_REC), written to --out after the last repetition. Every repetition instantiates and
 * initialises both FMUs afresh; only the stepping loop is timed (CLOCK_MONOTONIC).
 *
 *   bench_loop --plant LIB GUID RESOURCE_URI --controller LIB GUID RESOURCE_URI
 *              --steps N --step H --reps R --signals-file FILE
 *              --f-ext VR --u VR --plant-out VRS --ctrl-ref VRS --ctrl-meas VRS --ctrl-out VRS
 *              [--meas-index IS] [--plant-rec VRS] [--set ROLE KIND VR VALUE]... [--param VR VALUE]...
 *              [--out FILE]
 * VRS are comma-separated value references, IS comma-separated indices into PLANT_OUT (default
 * 0, 1, ...: the first values read); --set sets a parameter of ROLE (plant or controller) of
 * KIND real (fmi2SetReal) or integer (fmi2SetInteger: Integer and Enumeration variables) before
 * initialisation, in the order given; --param VR VALUE is --set controller real VR VALUE.
 * Prints "loop_s T1 T2 ..." and "median_s T". Exit status 1 on an FMU error.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAXV 64
#define MAXP 64

typedef struct {
    void *lib;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    const char *guid, *resources;
} fmu_lib;

typedef struct {
    fmu_lib plant, ctrl;
    long n;
    double h;
    int reps;
    fmi2ValueReference f_ext, u;
    fmi2ValueReference plant_out[MAXV], ctrl_in[MAXV], ctrl_out[MAXV], plant_rec[MAXV];
    size_t n_plant_out, n_ref, n_meas, n_ctrl_out, n_plant_rec, n_meas_index;
    size_t meas_index[MAXV];          /* controller measurement i = PLANT_OUT[meas_index[i]] */
    /* the parameters, in the order given: role 0 the plant, 1 the controller; kind 0 real, 1 integer */
    int param_role[MAXP], param_kind[MAXP];
    fmi2ValueReference param_vr[MAXP];
    double param_value[MAXP];
    size_t n_params;
    const char *out;
    double *signals;                  /* from --signals-file */
    const char *signals_file;
} config;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list args;
    (void)env, (void)category;
    if (status <= fmi2Warning)
        return;
    va_start(args, message);
    fprintf(stderr, "bench_loop: [%s] ", name ? name : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

/* a function pointer from dlsym, converted through a union (no object -> function pointer cast) */
static void *symbol(void *lib, const char *name, int *missing)
{
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "bench_loop: no %s in the FMU binary\n", name);
        *missing = 1;
    }
    return p;
}

#define LOAD(field, name) do { union { void *o; name##TYPE *f; } u_; u_.o = symbol(f->lib, #name, &missing); \
                               f->field = u_.f; } while (0)

static int load(fmu_lib *f, const char *path)
{
    int missing = 0;
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "bench_loop: %s\n", dlerror());
        return 1;
    }
    LOAD(instantiate, fmi2Instantiate);
    LOAD(setup_experiment, fmi2SetupExperiment);
    LOAD(enter_init, fmi2EnterInitializationMode);
    LOAD(exit_init, fmi2ExitInitializationMode);
    LOAD(set_real, fmi2SetReal);
    LOAD(set_integer, fmi2SetInteger);
    LOAD(get_real, fmi2GetReal);
    LOAD(do_step, fmi2DoStep);
    LOAD(terminate, fmi2Terminate);
    LOAD(free_instance, fmi2FreeInstance);
    return missing;
}

/* a comma-separated list of unsigned integers (at most MAXV) into out; returns how many */
static size_t parse_indices(const char *s, size_t *out)
{
    size_t n = 0;
    char *end;
    while (*s && n < MAXV) {
        out[n++] = (size_t)strtoul(s, &end, 10);
        if (end == s)
            break;
        s = *end == ',' ? end + 1 : end;
    }
    return n;
}

/* the same list as value references */
static size_t parse_vrs(const char *s, fmi2ValueReference *out)
{
    size_t idx[MAXV];
    const size_t n = parse_indices(s, idx);
    for (size_t i = 0; i < n; i++)
        out[i] = (fmi2ValueReference)idx[i];
    return n;
}

/* one parameter to set before initialisation; 0 if ROLE or KIND is not known */
static int add_param(config *c, const char *role, const char *kind, const char *vr, const char *value)
{
    int r = !strcmp(role, "plant") ? 0 : !strcmp(role, "controller") ? 1 : -1;
    int k = !strcmp(kind, "real") ? 0 : !strcmp(kind, "integer") ? 1 : -1;
    if (r < 0 || k < 0 || c->n_params >= MAXP)
        return 0;
    c->param_role[c->n_params] = r;
    c->param_kind[c->n_params] = k;
    c->param_vr[c->n_params] = (fmi2ValueReference)strtoul(vr, NULL, 10);
    c->param_value[c->n_params++] = strtod(value, NULL);
    return 1;
}

static int parse_args(int argc, char **argv, config *c)
{
    int i;
    size_t j;
    fmi2ValueReference meas[MAXV];
    memset(c, 0, sizeof *c);
    c->reps = 1;
    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        int left = argc - i - 1;
        if (!strcmp(a, "--plant") && left >= 3) {
            c->plant.guid = argv[i + 2], c->plant.resources = argv[i + 3];
            if (load(&c->plant, argv[i + 1])) return 1;
            i += 3;
        } else if (!strcmp(a, "--controller") && left >= 3) {
            c->ctrl.guid = argv[i + 2], c->ctrl.resources = argv[i + 3];
            if (load(&c->ctrl, argv[i + 1])) return 1;
            i += 3;
        } else if (!strcmp(a, "--steps") && left >= 1) c->n = atol(argv[++i]);
        else if (!strcmp(a, "--step") && left >= 1) c->h = strtod(argv[++i], NULL);
        else if (!strcmp(a, "--reps") && left >= 1) c->reps = atoi(argv[++i]);
        else if (!strcmp(a, "--f-ext") && left >= 1) c->f_ext = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
        else if (!strcmp(a, "--u") && left >= 1) c->u = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
        else if (!strcmp(a, "--plant-out") && left >= 1) c->n_plant_out = parse_vrs(argv[++i], c->plant_out);
        else if (!strcmp(a, "--ctrl-ref") && left >= 1) c->n_ref = parse_vrs(argv[++i], c->ctrl_in);
        else if (!strcmp(a, "--ctrl-meas") && left >= 1) c->n_meas = parse_vrs(argv[++i], meas);
        else if (!strcmp(a, "--ctrl-out") && left >= 1) c->n_ctrl_out = parse_vrs(argv[++i], c->ctrl_out);
        else if (!strcmp(a, "--meas-index") && left >= 1) c->n_meas_index = parse_indices(argv[++i], c->meas_index);
        else if (!strcmp(a, "--plant-rec") && left >= 1) c->n_plant_rec = parse_vrs(argv[++i], c->plant_rec);
        else if (!strcmp(a, "--param") && left >= 2 && add_param(c, "controller", "real", argv[i + 1], argv[i + 2]))
            i += 2;
        else if (!strcmp(a, "--set") && left >= 4 && add_param(c, argv[i + 1], argv[i + 2], argv[i + 3], argv[i + 4]))
            i += 4;
        else if (!strcmp(a, "--out") && left >= 1) c->out = argv[++i];
        else if (!strcmp(a, "--signals-file") && left >= 1) c->signals_file = argv[++i];
        else {
            fprintf(stderr, "bench_loop: bad argument %s\n", a);
            return 1;
        }
    }
    if (!c->n_meas_index) {                 /* default: the first values read */
        for (j = 0; j < c->n_meas; j++)
            c->meas_index[j] = j;
        c->n_meas_index = c->n_meas;
    }
    for (j = 0; j < c->n_meas_index; j++)
        if (c->meas_index[j] >= c->n_plant_out)
            c->n_meas_index = 0;             /* out of range: refused below */
    if (!c->plant.lib || !c->ctrl.lib || !c->signals_file || c->n <= 0 || !(c->h > 0) || c->reps < 1 || c->n_ref > 4
        || c->n_meas > c->n_plant_out || c->n_meas_index != c->n_meas || c->n_ref + c->n_meas > MAXV
        || c->n_ctrl_out < 1) {
        fprintf(stderr, "bench_loop: missing or inconsistent arguments (see the comment in bench_loop.c)\n");
        return 1;
    }
    memcpy(c->ctrl_in + c->n_ref, meas, c->n_meas * sizeof meas[0]);
    {
        size_t count = (size_t)(c->n + 1) * 5;
        FILE *f = fopen(c->signals_file, "rb");
        c->signals = malloc(count * sizeof *c->signals);
        if (!f || !c->signals || fread(c->signals, sizeof *c->signals, count, f) != count) {
            fprintf(stderr, "bench_loop: cannot read %zu doubles from %s\n", count, c->signals_file);
            if (f) fclose(f);
            return 1;
        }
        fclose(f);
    }
    return 0;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

#define CHECK(call, what) do { fmi2Status s_ = (call); if (s_ > fmi2Warning) { \
    fprintf(stderr, "bench_loop: %s returned status %d at t = %g s\n", what, (int)s_, t); goto fail; } } while (0)

/* one repetition: instantiate, initialise, the timed loop, terminate. 0 on success. */
static int run_once(const config *c, double *rec, size_t row_length, double *loop_s)
{
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component p = NULL, q = NULL;
    double in[MAXV];                         /* the controller's inputs: references, measurements */
    double *meas = in + c->n_ref;            /* the measurements after the references */
    const size_t ctrl_col = 6 + c->n_plant_out, rec_col = ctrl_col + c->n_ctrl_out;
    double t = 0.0, t0;
    size_t i;
    long k;
    int ok = 1;

    if (c->n_ref + c->n_meas > MAXV)
        return 1;
    p = c->plant.instantiate("plant", fmi2CoSimulation, c->plant.guid, c->plant.resources, &cb, fmi2False, fmi2False);
    q = c->ctrl.instantiate("controller", fmi2CoSimulation, c->ctrl.guid, c->ctrl.resources, &cb, fmi2False, fmi2False);
    if (!p || !q) {
        fprintf(stderr, "bench_loop: fmi2Instantiate failed\n");
        goto fail;
    }
    CHECK(c->plant.setup_experiment(p, fmi2False, 0.0, 0.0, fmi2True, (double)c->n * c->h), "fmi2SetupExperiment(plant)");
    CHECK(c->ctrl.setup_experiment(q, fmi2False, 0.0, 0.0, fmi2True, (double)c->n * c->h), "fmi2SetupExperiment(controller)");
    for (i = 0; i < c->n_params; i++) {
        const fmu_lib *f = c->param_role[i] ? &c->ctrl : &c->plant;
        fmi2Component x = c->param_role[i] ? q : p;
        if (c->param_kind[i]) {
            fmi2Integer v = (fmi2Integer)c->param_value[i];
            CHECK(f->set_integer(x, &c->param_vr[i], 1, &v), "fmi2SetInteger(parameter)");
        } else {
            CHECK(f->set_real(x, &c->param_vr[i], 1, &c->param_value[i]), "fmi2SetReal(parameter)");
        }
    }
    CHECK(c->plant.enter_init(p), "fmi2EnterInitializationMode(plant)");
    CHECK(c->plant.exit_init(p), "fmi2ExitInitializationMode(plant)");
    CHECK(c->ctrl.enter_init(q), "fmi2EnterInitializationMode(controller)");
    CHECK(c->ctrl.exit_init(q), "fmi2ExitInitializationMode(controller)");

    t0 = now();
    for (k = 0; k <= c->n; k++) {
        double *row = rec + (size_t)k * row_length;
        double F;
        t = 0.0 + (double)k * c->h;
        memcpy(row + 1, c->signals + (size_t)k * 5, 5 * sizeof *row);
        F = row[1];
        row[0] = t;
        memcpy(in, row + 2, c->n_ref * sizeof in[0]);
        CHECK(c->plant.set_real(p, &c->f_ext, 1, &F), "fmi2SetReal(plant.F_ext)");
        CHECK(c->plant.get_real(p, c->plant_out, c->n_plant_out, row + 6), "fmi2GetReal(plant outputs)");
        for (i = 0; i < c->n_meas; i++)
            meas[i] = row[6 + c->meas_index[i]];
        CHECK(c->ctrl.set_real(q, c->ctrl_in, c->n_ref + c->n_meas, in), "fmi2SetReal(controller inputs)");
        CHECK(c->ctrl.get_real(q, c->ctrl_out, c->n_ctrl_out, row + ctrl_col), "fmi2GetReal(controller outputs)");
        CHECK(c->plant.set_real(p, &c->u, 1, row + ctrl_col), "fmi2SetReal(plant.u)");
        if (c->n_plant_rec)
            CHECK(c->plant.get_real(p, c->plant_rec, c->n_plant_rec, row + rec_col), "fmi2GetReal(plant records)");
        if (k == c->n)
            break;
        CHECK(c->plant.do_step(p, t, c->h, fmi2True), "fmi2DoStep(plant)");
        CHECK(c->ctrl.do_step(q, t, c->h, fmi2True), "fmi2DoStep(controller)");
    }
    *loop_s = now() - t0;
    CHECK(c->plant.terminate(p), "fmi2Terminate(plant)");
    CHECK(c->ctrl.terminate(q), "fmi2Terminate(controller)");
    ok = 0;
fail:
    if (p) c->plant.free_instance(p);
    if (q) c->ctrl.free_instance(q);
    return ok;
}

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    config c;
    size_t row_length;
    double *rec, *times, median;
    int r;

    if (parse_args(argc, argv, &c))
        return 2;
    row_length = 6 + c.n_plant_out + c.n_ctrl_out + c.n_plant_rec;
    rec = malloc((size_t)(c.n + 1) * row_length * sizeof *rec);
    times = malloc((size_t)c.reps * sizeof *times);
    if (!rec || !times) {
        fprintf(stderr, "bench_loop: out of memory\n");
        return 2;
    }
    for (r = 0; r < c.reps; r++)
        if (run_once(&c, rec, row_length, &times[r]))
            return 1;
    printf("loop_s");
    for (r = 0; r < c.reps; r++)
        printf(" %.9f", times[r]);
    qsort(times, (size_t)c.reps, sizeof *times, compare);
    median = c.reps % 2 ? times[c.reps / 2] : 0.5 * (times[c.reps / 2 - 1] + times[c.reps / 2]);
    printf("\nmedian_s %.9f\n", median);
    if (c.out) {
        FILE *f = fopen(c.out, "wb");
        if (!f || fwrite(rec, sizeof *rec, (size_t)(c.n + 1) * row_length, f) != (size_t)(c.n + 1) * row_length) {
            fprintf(stderr, "bench_loop: cannot write %s\n", c.out);
            return 2;
        }
        fclose(f);
    }
    free(rec);
    free(times);
    free(c.signals);
    dlclose(c.plant.lib);
    dlclose(c.ctrl.lib);
    return 0;
}
