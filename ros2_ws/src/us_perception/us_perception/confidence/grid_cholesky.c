/* Multifrontal sparse Cholesky A = L L^T for a fixed nested-dissection tree of fronts (float64).
 *
 * Everything that depends only on the sparsity pattern (the tree, each front's variables, where
 * each edge weight and each child update goes) is computed once in Python (grid_cholesky.py) and
 * passed in as int32 arrays; this file only does the numbers, straight from the image's edge
 * weights. Dense blocks are column-major.
 *
 * Front f (postorder: children before parents) has m = s + b variables: its s separator
 * variables (eliminated here) then its b boundary variables (eliminated by ancestors), sorted by
 * elimination order. Factorising f: F = its entries of A + children's update matrices;
 * F11 = L11 L11^T, L21 = F21 L11^-T, update U = F22 - L21 L21^T goes on a stack for the parent.
 * In postorder the children's updates are exactly the top entries of that stack. The first s
 * columns of F are factorised in place in the factor array, the trailing b x b block in a work
 * buffer that is then pushed.
 *
 * BLAS / LAPACK come in as function pointers (scipy.linalg.cython_blas / cython_lapack, LP64
 * Fortran interface), so nothing is linked at build time. Small fronts use plain loops: a BLAS
 * call costs more than the arithmetic there.
 */
#include <math.h>
#include <pthread.h>
#include <string.h>

typedef void (*potrf_t)(const char *, const int *, double *, const int *, int *);
typedef void (*trsm_t)(const char *, const char *, const char *, const char *, const int *, const int *,
                       const double *, const double *, const int *, double *, const int *);
typedef void (*syrk_t)(const char *, const char *, const int *, const int *, const double *, const double *,
                       const int *, const double *, double *, const int *);

static potrf_t blas_potrf;
static trsm_t blas_trsm;
static syrk_t blas_syrk;

/* Fronts of at most this many variables use the loops. */
#define SMALL_FRONT 48

void gc_set_blas(potrf_t potrf, trsm_t trsm, syrk_t syrk) {
    blas_potrf = potrf;
    blas_trsm = trsm;
    blas_syrk = syrk;
}

/* Partial factorisation of one front held as two blocks: its first s columns P (m x s, leading
 * dimension m; they become L11 over L21 in place) and the trailing block Q (b x b, leading
 * dimension b; it becomes the update U = Q - L21 L21^T). Lower triangles only. Returns 0 or
 * 1 + the column of a non-positive pivot. */
static int small_partial_cholesky(double *P, double *Q, int m, int s) {
    int b = m - s;
    for (int k = 0; k < s; ++k) {
        double *col = P + (long)k * m;
        double d = col[k];
        if (!(d > 0.0)) return k + 1;
        d = __builtin_sqrt(d);
        col[k] = d;
        double inv = 1.0 / d;
        for (int i = k + 1; i < m; ++i) col[i] *= inv;
        for (int j = k + 1; j < s; ++j) {
            double ljk = col[j];
            if (ljk == 0.0) continue;
            double *cj = P + (long)j * m;
            for (int i = j; i < m; ++i) cj[i] -= col[i] * ljk;
        }
        const double *tail = col + s;
        for (int j = 0; j < b; ++j) {
            double ljk = tail[j];
            if (ljk == 0.0) continue;
            double *cj = Q + (long)j * b;
            for (int i = j; i < b; ++i) cj[i] -= tail[i] * ljk;
        }
    }
    return 0;
}

static int blas_partial_cholesky(double *P, double *Q, int m, int s) {
    int info = 0, b = m - s;
    const double one = 1.0, minus_one = -1.0;
    blas_potrf("L", &s, P, &m, &info);
    if (info != 0) return info;
    if (b > 0) {
        blas_trsm("R", "L", "T", "N", &b, &s, &one, P, &m, P + s, &m);
        blas_syrk("L", "N", &b, &s, &minus_one, P + s, &m, &one, Q, &b);
    }
    return 0;
}

/* Everything that depends only on the pattern (grid_cholesky.py builds it once per image shape).
 *   sep[f], bnd[f]      separator / boundary sizes of front f (m = s + b variables)
 *   asm_ptr, asm_src, asm_pos: for k in asm_ptr[f] .. asm_ptr[f+1], the value weights[asm_src[k]]
 *                       (or -weights[-1 - asm_src[k]] if asm_src[k] < 0) is added to P[asm_pos[k]]
 *                       if asm_pos[k] >= 0, else to Q[-1 - asm_pos[k]]: a diagonal entry of A is the
 *                       sum of the weights at its pixel, an off-diagonal one minus an edge's weight
 *   ext_ptr, ext_rel    positions (0 .. m_parent - 1) in the parent front of front f's boundary variables
 *   run_ptr, run_start, run_dst: the same as runs of consecutive positions (run_ptr[f] .. run_ptr[f+1]
 *                       indexes run_start, which ends with bnd[f]; run_dst has one entry fewer per front)
 *   n_children[f]       number of children of f
 *   vars_ptr, vars      front f's m variables (separator then boundary), the unknowns' own numbering
 *   factor_ptr[f]       offset of front f's block P (L11 over L21 once factorised) in the factor
 *   split, top          with two threads: fronts [0, split) and [split, top) are two whole subtrees,
 *                       done at once; fronts [top, n_fronts) (their ancestors) follow on one thread.
 *                       split = 0: no split.
 *   owned_b, n_owned_b  the variables eliminated in [split, top);
 *   shared_b, n_shared_b the other variables that [split, top) updates in the forward solve.
 */
typedef struct {
    int n_fronts;
    const int *sep, *bnd, *asm_ptr, *asm_src, *asm_pos, *ext_ptr, *ext_rel, *run_ptr, *run_start, *run_dst;
    const int *n_children, *vars_ptr, *vars;
    const long *factor_ptr;
    int split, top, n_owned_b, n_shared_b;
    const int *owned_b, *shared_b;
} gc_plan;

/* Work space of one thread: trailing block (max b^2), update stack (peak size) and its records
 * (n_fronts + 1 each), solve buffers (max m; n for the copy of x; n_shared_b). */
typedef struct {
    double *trailing, *stack, *work, *x, *saved;
    long *stack_offsets;
    int *stack_fronts;
    long top;   /* doubles used on the stack */
    int depth;  /* updates on the stack */
} gc_workspace;

/* Factorise fronts first .. last-1 in postorder on one thread's stack. Returns 0 or -(f + 1). */
static int factorise_range(const gc_plan *p, const double *weights, double *factor, gc_workspace *w, int first,
                           int last) {
    for (int f = first; f < last; ++f) {
        int s = p->sep[f], b = p->bnd[f], m = s + b;
        double *P = factor + p->factor_ptr[f], *Q = w->trailing;
        for (int j = 0; j < s; ++j) memset(P + (long)j * m + j, 0, sizeof(double) * (size_t)(m - j));
        for (int j = 0; j < b; ++j) memset(Q + (long)j * b + j, 0, sizeof(double) * (size_t)(b - j));
        for (int k = p->asm_ptr[f]; k < p->asm_ptr[f + 1]; ++k) {
            int pos = p->asm_pos[k], src = p->asm_src[k];
            double v = src >= 0 ? weights[src] : -weights[-1 - src];
            if (pos >= 0) P[pos] += v;
            else Q[-1 - pos] += v;
        }
        /* extend-add the children's updates (the top n_children[f] stack entries). A child's
         * boundary lands in runs of consecutive parent positions: run r covers child rows
         * run_start[r] .. run_start[r+1]-1, at parent rows from run_dst[r]. A parent column
         * below s lies in P (rows 0 .. m-1), one from s on in Q (rows s .. m-1, shifted by s). */
        for (int c = 0; c < p->n_children[f]; ++c) {
            int child = w->stack_fronts[w->depth - 1 - c];
            const double *u = w->stack + w->stack_offsets[w->depth - 1 - c];
            const int *rel = p->ext_rel + p->ext_ptr[child];
            const int *start = p->run_start + p->run_ptr[child];
            const int *dst0 = p->run_dst + p->run_ptr[child] - child;
            int n_runs = p->run_ptr[child + 1] - p->run_ptr[child] - 1;
            int bc = p->bnd[child];
            for (int j = 0, r = 0; j < bc; ++j) {
                int col = rel[j];
                double *dst = col < s ? P + (long)col * m : Q + (long)(col - s) * b - s;
                const double *src = u + (long)j * bc;
                while (start[r + 1] <= j) ++r;
                for (int q = r; q < n_runs; ++q) {
                    int lo = start[q] > j ? start[q] : j, hi = start[q + 1];
                    double *d = dst + dst0[q] - start[q];
                    for (int i = lo; i < hi; ++i) d[i] += src[i];
                }
            }
        }
        if (p->n_children[f] > 0) {
            w->depth -= p->n_children[f];
            w->top = w->stack_offsets[w->depth];
        }
        int info = (m <= SMALL_FRONT) ? small_partial_cholesky(P, Q, m, s) : blas_partial_cholesky(P, Q, m, s);
        if (info != 0) return -(f + 1);
        if (b > 0) {
            double *u = w->stack + w->top;
            for (int j = 0; j < b; ++j)
                memcpy(u + (long)j * b + j, Q + (long)j * b + j, sizeof(double) * (size_t)(b - j));
            w->stack_offsets[w->depth] = w->top;
            w->stack_fronts[w->depth] = f;
            ++w->depth;
            w->top += (long)b * b;
        }
    }
    return 0;
}

typedef struct {
    const gc_plan *plan;
    const double *weights;
    double *factor;
    gc_workspace *w;
    int status;
} factor_job;

static void *run_factor_job(void *arg) {
    factor_job *job = arg;
    job->status = factorise_range(job->plan, job->weights, job->factor, job->w, job->plan->split, job->plan->top);
    return NULL;
}

/* Numeric factorisation of A for new edge weights (the flat buffer of lattice.edge_weight_buffer),
 * on one or two threads (w1 is used only with two). Returns 0, or -(f + 1) if front f is not
 * positive definite, or 1 if the second thread could not be started. */
int gc_factorise(const gc_plan *p, const double *weights, double *factor, gc_workspace *w0, gc_workspace *w1,
                 int threads) {
    w0->top = 0;
    w0->depth = 0;
    if (threads < 2 || p->split == 0) return factorise_range(p, weights, factor, w0, 0, p->n_fronts);
    w1->top = 0;
    w1->depth = 0;
    factor_job job = {p, weights, factor, w1, 0};
    pthread_t helper;
    if (pthread_create(&helper, NULL, run_factor_job, &job) != 0) return 1;
    int status = factorise_range(p, weights, factor, w0, 0, p->split);
    pthread_join(helper, NULL);
    if (status != 0) return status;
    if (job.status != 0) return job.status;
    /* The second subtree left exactly its root's update on its stack: move it onto the first
     * stack, above the first subtree's, which is the postorder the common ancestors expect. */
    long size = w1->top;
    memcpy(w0->stack + w0->top, w1->stack, sizeof(double) * (size_t)size);
    w0->stack_offsets[w0->depth] = w0->top;
    w0->stack_fronts[w0->depth] = w1->stack_fronts[0];
    ++w0->depth;
    w0->top += size;
    return factorise_range(p, weights, factor, w0, p->top, p->n_fronts);
}

static void forward_range(const gc_plan *p, const double *factor, double *x, double *work, int first, int last) {
    for (int f = first; f < last; ++f) { /* L y = rhs */
        int s = p->sep[f], m = s + p->bnd[f];
        const int *v = p->vars + p->vars_ptr[f];
        const double *L = factor + p->factor_ptr[f];
        for (int i = 0; i < m; ++i) work[i] = x[v[i]];
        for (int k = 0; k < s; ++k) {
            const double *col = L + (long)k * m;
            double yk = work[k] / col[k];
            work[k] = yk;
            if (yk != 0.0)
                for (int i = k + 1; i < m; ++i) work[i] -= col[i] * yk;
        }
        for (int i = 0; i < m; ++i) x[v[i]] = work[i];
    }
}

static void backward_range(const gc_plan *p, const double *factor, double *x, double *work, int first, int last) {
    for (int f = last - 1; f >= first; --f) { /* L^T x = y */
        int s = p->sep[f], m = s + p->bnd[f];
        const int *v = p->vars + p->vars_ptr[f];
        const double *L = factor + p->factor_ptr[f];
        for (int i = 0; i < m; ++i) work[i] = x[v[i]];
        for (int k = s - 1; k >= 0; --k) {
            const double *col = L + (long)k * m;
            double acc = work[k];
            for (int i = k + 1; i < m; ++i) acc -= col[i] * work[i];
            work[k] = acc / col[k];
        }
        for (int i = 0; i < s; ++i) x[v[i]] = work[i];
    }
}

typedef struct {
    const gc_plan *plan;
    const double *factor;
    double *x, *work;
    int forward;
} solve_job;

static void *run_solve_job(void *arg) {
    solve_job *job = arg;
    if (job->forward) forward_range(job->plan, job->factor, job->x, job->work, job->plan->split, job->plan->top);
    else backward_range(job->plan, job->factor, job->x, job->work, job->plan->split, job->plan->top);
    return NULL;
}

/* Solve L L^T x = rhs in place on x (length n). With two threads the two subtrees run at once:
 * forward on a copy of x for the second one (it also updates the shared ancestors' entries, which
 * are then added up), backward on x itself (each subtree writes only its own variables). Returns
 * 0, or 1 if the second thread could not be started. */
int gc_solve(const gc_plan *p, const double *factor, double *x, int n, gc_workspace *w0, gc_workspace *w1,
             int threads) {
    if (threads < 2 || p->split == 0) {
        forward_range(p, factor, x, w0->work, 0, p->n_fronts);
        backward_range(p, factor, x, w0->work, 0, p->n_fronts);
        return 0;
    }
    pthread_t helper;
    memcpy(w1->x, x, sizeof(double) * (size_t)n);
    for (int k = 0; k < p->n_shared_b; ++k) w1->saved[k] = x[p->shared_b[k]];
    solve_job job = {p, factor, w1->x, w1->work, 1};
    if (pthread_create(&helper, NULL, run_solve_job, &job) != 0) return 1;
    forward_range(p, factor, x, w0->work, 0, p->split);
    pthread_join(helper, NULL);
    for (int k = 0; k < p->n_owned_b; ++k) x[p->owned_b[k]] = w1->x[p->owned_b[k]];
    for (int k = 0; k < p->n_shared_b; ++k) x[p->shared_b[k]] += w1->x[p->shared_b[k]] - w1->saved[k];
    forward_range(p, factor, x, w0->work, p->top, p->n_fronts);
    backward_range(p, factor, x, w0->work, p->top, p->n_fronts);
    solve_job back = {p, factor, x, w1->work, 0};
    if (pthread_create(&helper, NULL, run_solve_job, &back) != 0) return 1;
    backward_range(p, factor, x, w0->work, 0, p->split);
    pthread_join(helper, NULL);
    return 0;
}

/* ---- Edge weights of an image, fused and on up to two threads (the fast mode's input) ----
 * The same arithmetic, in the same order, as image.attenuated_image + lattice.edge_weight_buffer:
 * a = (x - min) / (ptp + eps) * attenuation[row]; d = |a(p) - a(q)| per edge family (vertical,
 * diagonal, anti-diagonal, horizontal, row-major, back to back in `out`); d /= max d + eps; gamma
 * added on the last three families; w = exp(d * (-beta / (max d + eps))) + floor. */

typedef struct weights_job {
    int height, width, part, parts;
    const double *image, *attenuation;
    double *scratch, *out;
    double beta, gamma, eps, floor;
    double lo, hi, first_max, second_max;  /* this part's reductions */
    pthread_barrier_t *barrier;
    struct weights_job *all;
} weights_job;

static void share(weights_job *job) {
    if (job->parts > 1) pthread_barrier_wait(job->barrier);
}

static void *run_weights_job(void *arg) {
    weights_job *job = arg;
    int h = job->height, w = job->width;
    long n_pixels = (long)h * w;
    long sizes[4] = {(long)(h - 1) * w, (long)(h - 1) * (w - 1), (long)(h - 1) * (w - 1), (long)h * (w - 1)};
    long total = sizes[0] + sizes[1] + sizes[2] + sizes[3];
    long p0 = n_pixels * job->part / job->parts, p1 = n_pixels * (job->part + 1) / job->parts;
    long e0 = total * job->part / job->parts, e1 = total * (job->part + 1) / job->parts;
    weights_job *jobs = job->all;
    /* 1. image range */
    double lo = job->image[p0], hi = job->image[p0];
    for (long k = p0; k < p1; ++k) {
        double v = job->image[k];
        lo = v < lo ? v : lo;
        hi = v > hi ? v : hi;
    }
    job->lo = lo;
    job->hi = hi;
    share(job);
    for (int k = 0; k < job->parts; ++k) {
        lo = jobs[k].lo < lo ? jobs[k].lo : lo;
        hi = jobs[k].hi > hi ? jobs[k].hi : hi;
    }
    /* 2. attenuated image */
    double range = (hi - lo) + job->eps;
    for (long k = p0; k < p1; ++k) job->scratch[k] = (job->image[k] - lo) / range * job->attenuation[k / w];
    share(job);
    /* 3. differences, their maximum: this part takes its share of the rows of each family */
    const double *a = job->scratch;
    double first = 0.0, *d = job->out;
    int shapes[4][2] = {{h - 1, w}, {h - 1, w - 1}, {h - 1, w - 1}, {h, w - 1}};
    for (int family = 0; family < 4; ++family) {
        int fh = shapes[family][0], fw = shapes[family][1];
        int r0 = (int)((long)fh * job->part / job->parts), r1 = (int)((long)fh * (job->part + 1) / job->parts);
        for (int r = r0; r < r1; ++r) {
            const double *up = a + (long)r * w, *down = a + (long)(r + 1) * w;
            double *row = d + (long)r * fw;
            for (int c = 0; c < fw; ++c) {
                double diff;
                switch (family) {
                    case 0: diff = down[c] - up[c]; break;
                    case 1: diff = down[c + 1] - up[c]; break;
                    case 2: diff = down[c] - up[c + 1]; break;
                    default: diff = up[c + 1] - up[c]; break;
                }
                diff = diff < 0.0 ? -diff : diff;
                row[c] = diff;
                first = diff > first ? diff : first;
            }
        }
        d += (long)fh * fw;
    }
    job->first_max = first;
    share(job);
    for (int k = 0; k < job->parts; ++k) first = jobs[k].first_max > first ? jobs[k].first_max : first;
    /* 4. normalise, gamma, the new maximum */
    double scale = first + job->eps, second = 0.0;
    for (long k = e0; k < e1; ++k) {
        double s = job->out[k] / scale;
        if (k >= sizes[0]) s += job->gamma;
        job->out[k] = s;
        second = s > second ? s : second;
    }
    job->second_max = second;
    share(job);
    for (int k = 0; k < job->parts; ++k) second = jobs[k].second_max > second ? jobs[k].second_max : second;
    /* 5. weights */
    double factor = -job->beta / (second + job->eps);
    for (long k = e0; k < e1; ++k) job->out[k] = exp(job->out[k] * factor) + job->floor;
    return NULL;
}

/* Returns 0, or 1 if the second thread could not be started (nothing is written then). */
int gc_edge_weights(int height, int width, const double *image, const double *attenuation, double beta,
                    double gamma, double eps, double floor_weight, double *scratch, double *out, int threads) {
    weights_job jobs[2];
    pthread_barrier_t barrier;
    int parts = threads >= 2 ? 2 : 1;
    if (parts == 2 && pthread_barrier_init(&barrier, NULL, 2) != 0) parts = 1;
    for (int k = 0; k < parts; ++k)
        jobs[k] = (weights_job){height, width, k, parts, image, attenuation, scratch, out, beta, gamma, eps,
                                floor_weight, 0, 0, 0, 0, &barrier, jobs};
    if (parts == 1) {
        run_weights_job(&jobs[0]);
        return 0;
    }
    pthread_t helper;
    if (pthread_create(&helper, NULL, run_weights_job, &jobs[1]) != 0) {
        pthread_barrier_destroy(&barrier);
        return 1;
    }
    run_weights_job(&jobs[0]);
    pthread_join(helper, NULL);
    pthread_barrier_destroy(&barrier);
    return 0;
}
