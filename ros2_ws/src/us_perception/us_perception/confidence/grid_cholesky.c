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
 * In postorder the children's updates are exactly the top entries of that stack. The first s
 * columns of F are factorised in place in the factor array, the trailing b x b block in a work
 * buffer that is then pushed.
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

/* Numeric factorisation. Returns 0, or -(f + 1) if front f is not positive definite.
 *   values[]            lower-triangle values of A (CSC slot order of the pattern)
 *   sep[f], bnd[f]      separator / boundary sizes of front f (m = s + b variables)
 *   asm_ptr, asm_slot, asm_pos: for k in asm_ptr[f] .. asm_ptr[f+1], values[asm_slot[k]] goes to
 *                       P[asm_pos[k]] if asm_pos[k] >= 0, else to Q[-1 - asm_pos[k]]
 *   ext_ptr, ext_rel    positions (0 .. m_parent - 1) in the parent front of front f's boundary variables
 *   run_ptr, run_start, run_dst: the same as runs of consecutive positions (run_ptr[f] .. run_ptr[f+1]
 *                       indexes run_start, which ends with bnd[f]; run_dst has one entry fewer per front)
 *   n_children[f]       number of children of f
 *   factor_ptr[f]       offset of front f's block P (L11 over L21 once factorised) in factor[]
 *   trailing, stack     work space: max b^2 doubles; peak stack size (computed in Python)
 */
int gc_factorise(int n_fronts, const double *values, const int *sep, const int *bnd, const int *asm_ptr,
                 const int *asm_slot, const int *asm_pos, const int *ext_ptr, const int *ext_rel,
                 const int *run_ptr, const int *run_start, const int *run_dst, const int *n_children,
                 const long *factor_ptr, double *factor, double *trailing, double *stack, long *stack_offsets,
                 int *stack_fronts) {
    long top = 0;     /* doubles used on the stack */
    int depth = 0;    /* updates on the stack */
    for (int f = 0; f < n_fronts; ++f) {
        int s = sep[f], b = bnd[f], m = s + b;
        double *P = factor + factor_ptr[f], *Q = trailing;
        for (int j = 0; j < s; ++j) memset(P + (long)j * m + j, 0, sizeof(double) * (size_t)(m - j));
        for (int j = 0; j < b; ++j) memset(Q + (long)j * b + j, 0, sizeof(double) * (size_t)(b - j));
        for (int k = asm_ptr[f]; k < asm_ptr[f + 1]; ++k) {
            int pos = asm_pos[k];
            if (pos >= 0) P[pos] += values[asm_slot[k]];
            else Q[-1 - pos] += values[asm_slot[k]];
        }
        /* extend-add the children's updates (the top n_children[f] stack entries). A child's
         * boundary lands in runs of consecutive parent positions: run r covers child rows
         * run_start[r] .. run_start[r+1]-1, at parent rows from run_dst[r]. A parent column
         * below s lies in P (rows 0 .. m-1), one from s on in Q (rows s .. m-1, shifted by s). */
        for (int c = 0; c < n_children[f]; ++c) {
            int child = stack_fronts[depth - 1 - c];
            const double *u = stack + stack_offsets[depth - 1 - c];
            const int *rel = ext_rel + ext_ptr[child];
            const int *start = run_start + run_ptr[child];
            const int *dst0 = run_dst + run_ptr[child] - child;
            int n_runs = run_ptr[child + 1] - run_ptr[child] - 1;
            int bc = bnd[child];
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
        if (n_children[f] > 0) {
            depth -= n_children[f];
            top = stack_offsets[depth];
        }
        int info = (m <= SMALL_FRONT) ? small_partial_cholesky(P, Q, m, s) : blas_partial_cholesky(P, Q, m, s);
        if (info != 0) return -(f + 1);
        if (b > 0) {
            double *u = stack + top;
            for (int j = 0; j < b; ++j)
                memcpy(u + (long)j * b + j, Q + (long)j * b + j, sizeof(double) * (size_t)(b - j));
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
