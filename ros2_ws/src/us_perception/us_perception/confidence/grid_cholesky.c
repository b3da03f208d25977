/* Multifrontal sparse Cholesky A = L L^T for a fixed nested-dissection tree of fronts (float64).
 *
 * Everything that depends only on the sparsity pattern (the tree, each front's variables, where
 * each matrix value and each child update goes) is computed once in Python (grid_cholesky.py) and
 * passed in as int32 arrays; this file only does the numbers. Dense blocks are column-major.
 *
 * Front f (postorder: children before parents) has m = s + b variables: its s separator
 * variables (eliminated here) then its b boundary variables (eliminated by ancestors), sorted by
 * elimination order. Factorising f: F = assembled values + children's update matrices;
 * F11 = L11 L11^T, L21 = F21 L11^-T, update U = F22 - L21 L21^T goes on a stack for the parent.
 * In postorder the children's updates are exactly the top entries of that stack.
 *
 * BLAS / LAPACK come in as function pointers (scipy.linalg.cython_blas / cython_lapack, LP64
 * Fortran interface), so nothing is linked at build time. Small fronts use plain loops: a BLAS
 * call costs more than the arithmetic there.
 */
#include <string.h>

typedef void (*potrf_t)(const char *, const int *, double *, const int *, int *);
typedef void (*trsm_t)(const char *, const char *, const char *, const char *, const int *, const int *,
                       const double *, const double *, const int *, double *, const int *);
typedef void (*syrk_t)(const char *, const char *, const int *, const int *, const double *, const double *,
                       const int *, const double *, double *, const int *);

static potrf_t blas_potrf;
static trsm_t blas_trsm;
static syrk_t blas_syrk;

/* Fronts with m below this use the loops. */
#define SMALL_FRONT 48

void gc_set_blas(potrf_t potrf, trsm_t trsm, syrk_t syrk) {
    blas_potrf = potrf;
    blas_trsm = trsm;
    blas_syrk = syrk;
}

/* Partial factorisation of the m x m front F (lower triangle, leading dimension m). Returns 0 or
 * 1 + the column of a non-positive pivot. */
static int small_partial_cholesky(double *F, int m, int s) {
    for (int k = 0; k < s; ++k) {
        double *col = F + (long)k * m;
        double d = col[k];
        if (!(d > 0.0)) return k + 1;
        d = __builtin_sqrt(d);
        col[k] = d;
        double inv = 1.0 / d;
        for (int i = k + 1; i < m; ++i) col[i] *= inv;
        for (int j = k + 1; j < m; ++j) {
            double ljk = col[j];
            if (ljk == 0.0) continue;
            double *cj = F + (long)j * m;
            for (int i = j; i < m; ++i) cj[i] -= col[i] * ljk;
        }
    }
    return 0;
}

static int blas_partial_cholesky(double *F, int m, int s) {
    int info = 0, b = m - s;
    const double one = 1.0, minus_one = -1.0;
    blas_potrf("L", &s, F, &m, &info);
    if (info != 0) return info;
    if (b > 0) {
        blas_trsm("R", "L", "T", "N", &b, &s, &one, F, &m, F + s, &m);
        blas_syrk("L", "N", &b, &s, &minus_one, F + s, &m, &one, F + s + (long)s * m, &m);
    }
    return 0;
}

/* Numeric factorisation. Returns 0, or -(f + 1) if front f is not positive definite.
 *   values[]            lower-triangle values of A (CSC slot order of the pattern)
 *   sep[f], bnd[f]      separator / boundary sizes of front f
 *   asm_ptr, asm_slot, asm_pos: F[asm_pos[k]] = values[asm_slot[k]] for k in asm_ptr[f] .. asm_ptr[f+1]
 *   ext_ptr, ext_rel    positions in the parent front of front f's boundary variables
 *   run_ptr, run_start, run_dst: the same as runs of consecutive positions (run_ptr[f] .. run_ptr[f+1]
 *                       indexes run_start, which ends with bnd[f]; run_dst has one entry fewer per front)
 *   n_children[f]       number of children of f
 *   factor_ptr[f]       offset of front f's m x s block (L11 over L21) in factor[]
 *   front, stack        work space: max m^2 doubles; peak stack size (computed in Python)
 */
int gc_factorise(int n_fronts, const double *values, const int *sep, const int *bnd, const int *asm_ptr,
                 const int *asm_slot, const int *asm_pos, const int *ext_ptr, const int *ext_rel,
                 const int *run_ptr, const int *run_start, const int *run_dst, const int *n_children,
                 const long *factor_ptr, double *factor, double *front, double *stack, long *stack_offsets,
                 int *stack_fronts) {
    long top = 0;     /* doubles used on the stack */
    int depth = 0;    /* updates on the stack */
    for (int f = 0; f < n_fronts; ++f) {
        int s = sep[f], b = bnd[f], m = s + b;
        for (int j = 0; j < m; ++j) memset(front + (long)j * m + j, 0, sizeof(double) * (size_t)(m - j));
        for (int k = asm_ptr[f]; k < asm_ptr[f + 1]; ++k) front[asm_pos[k]] += values[asm_slot[k]];
        /* extend-add the children's updates (the top n_children[f] stack entries). A child's
         * boundary lands in runs of consecutive parent positions: run r covers child rows
         * run_start[r] .. run_start[r+1]-1, at parent rows from run_dst[r]. */
        for (int c = 0; c < n_children[f]; ++c) {
            int child = stack_fronts[depth - 1 - c];
            const double *u = stack + stack_offsets[depth - 1 - c];
            const int *rel = ext_rel + ext_ptr[child];
            const int *start = run_start + run_ptr[child];
            const int *dst0 = run_dst + run_ptr[child] - child;
            int n_runs = run_ptr[child + 1] - run_ptr[child] - 1;
            int bc = bnd[child];
            for (int j = 0, r = 0; j < bc; ++j) {
                double *dst = front + (long)rel[j] * m;
                const double *src = u + (long)j * bc;
                while (start[r + 1] <= j) ++r;
                for (int q = r; q < n_runs; ++q) {
                    int lo = start[q] > j ? start[q] : j, hi = start[q + 1];
                    double *d = dst + dst0[q] - start[q];
                    for (int i = lo; i < hi; ++i) d[i] += src[i];
                }
            }
        }
        if (n_children[f] > 0) {
            depth -= n_children[f];
            top = stack_offsets[depth];
        }
        int info = (m <= SMALL_FRONT) ? small_partial_cholesky(front, m, s) : blas_partial_cholesky(front, m, s);
        if (info != 0) return -(f + 1);
        memcpy(factor + factor_ptr[f], front, sizeof(double) * (size_t)m * (size_t)s);
        if (b > 0) {
            double *u = stack + top;
            for (int j = 0; j < b; ++j) memcpy(u + (long)j * b + j, front + (long)(s + j) * m + s + j,
                                               sizeof(double) * (size_t)(b - j));
            stack_offsets[depth] = top;
            stack_fronts[depth] = f;
            ++depth;
            top += (long)b * b;
        }
    }
    return 0;
}

/* Solve L L^T x = rhs in place on x (length n, the unknowns' own numbering).
 *   vars_ptr, vars: front f's m variables (separator then boundary), global indices */
void gc_solve(int n_fronts, const int *sep, const int *bnd, const int *vars_ptr, const int *vars,
              const long *factor_ptr, const double *factor, double *x, double *work) {
    for (int f = 0; f < n_fronts; ++f) { /* forward: L y = rhs */
        int s = sep[f], m = s + bnd[f];
        const int *v = vars + vars_ptr[f];
        const double *L = factor + factor_ptr[f];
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
    for (int f = n_fronts - 1; f >= 0; --f) { /* backward: L^T x = y */
        int s = sep[f], m = s + bnd[f];
        const int *v = vars + vars_ptr[f];
        const double *L = factor + factor_ptr[f];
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
