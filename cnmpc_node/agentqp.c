/* One agent's corridor QP of sqp-corridor with its repairs (cnmpc_node/agent_qp.py), calling
 * DAQP's C API directly: the loop of CorridorSqp._agent_qp (cnmpc_node/sqp.py) without the
 * Python around each DAQP call.
 *
 *   min 1/2 dU'H dU + g'dU + c1 s + 1/2 c2 s^2   (s >= 0: the slack the soft rows share)
 *   lbx <= dU <= ubx,   A_r dU + soft_r s >= lba_r   for the rows r in the QP
 *
 * The QP starts with the rows marked active; a row left out (real, not yet in) that the
 * answer violates is added and the QP solved again, DAQP starting from the bounds and rows the
 * solve before found active (their sense flags from its multipliers); after max_repairs rounds
 * every real row goes in. The same rows are added in the same order as the Python loop, so
 * DAQP gets the same problems.
 *
 * A repair only appends rows: H, g and the bounds are those of the solve before. With `kept`
 * (the addresses of DAQP's setup_daqp_main, daqp_solve, daqp_update_d, free_daqp_workspace
 * and free_daqp_ldp) the loop keeps DAQP's workspace across the repairs: Rinv (the factor of
 * H), v, the rows of M = A Rinv already formed and the working set's LDL factors stay, and a
 * repair forms only the new rows of M (as daqp_update_M does for a factor already normalised)
 * and d (daqp_update_d), then DAQP goes on from the working set it ended with. Without it,
 * or whenever the workspace is in a state this does not cover (see append_rows), each round
 * is a fresh daqp_quadprog with the working set passed in its sense flags, as before. Either
 * way the QPs are the same; the kept workspace's answers agree with the fresh ones to DAQP's
 * tolerance (the new rows of M round differently, and the working set's factors were built
 * in another order).
 *
 * DAQP's structs below are those of daqp 0.11's include/types.h and include/api.h (MIT
 * licence); agent_qp.py loads this kernel only with daqp 0.11 installed and passes the
 * addresses of its functions (the daqp package's extension exports DAQP's C API).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
  int n;
  int m;
  int ms;
  double *H;
  double *f;
  double *A;
  double *bupper;
  double *blower;
  int *sense;
  int *break_points;
  int nh;
  int problem_type;
} DAQPProblem;

typedef struct {
  double *x;
  double *lam;
  double fval;
  double soft_slack;
  int exitflag;
  int iter;
  int nodes;
  double solve_time;
  double setup_time;
} DAQPResult;

/* DAQPWorkspace of daqp 0.11, field for field (the structs it points to only by pointer). */
typedef struct {
  DAQPProblem *qp;
  int n;
  int m;
  int ms;
  double *M;
  double *dupper;
  double *dlower;
  double *Rinv;
  double *v;
  int *sense;
  double *scaling;
  double *RinvD;
  double *x;
  double *xold;
  double *lam;
  double *lam_star;
  double *u;
  double fval;
  double *L;
  double *D;
  double *xldl;
  double *zldl;
  int reuse_ind;
  int *WS;
  int n_active;
  int iterations;
  int sing_ind;
  int *prox_mask;
  int n_prox;
  double soft_slack;
  const double *settings; /* DAQPSettings: primal_tol, dual_tol, zero_tol, ... */
  void *bnb;
  int outer_iter;
  void *hierarchy;
  void *avi;
  void *eq;
  void *timer;
  double *Mu;
  double *rho_ls;
  double *rho_us;
  double *w_ls;
  double *w_us;
  int state;
} DAQPWorkspace;

typedef void (*daqp_quadprog_t)(DAQPResult *res, DAQPProblem *qp, void *settings);
typedef int (*daqp_setup_t)(DAQPProblem *qp, DAQPWorkspace *work, double *setup_time, int mask);
typedef void (*daqp_solve_t)(DAQPResult *res, DAQPWorkspace *work);
typedef int (*daqp_update_d_t)(DAQPWorkspace *work, double *bupper, double *blower);
typedef void (*daqp_free_t)(DAQPWorkspace *work);

/* daqp 0.11's include/constants.h */
#define UPDATE_UNCONSTRAINED 64
#define UPDATE_ELIMINATE 128
#define STATE_PENDING 63
#define STATE_UNCONSTRAINED 256
#define STATE_RINV_NORMALIZED 512
#define STATE_CHOLESKY_PENDING 4096
#define STATE_PRESOLVED 16384
#define SETTINGS_ZERO_TOL 2
#define R_OFFSET(j, n) (((2 * (n) - (j) - 1) * (j)) / 2)

#define NU 3 /* inputs a stage (condense.c's NU): stage k's rows have NU (k + 1) columns */
#define ACTIVE 1
#define LOWER 2
#define INF 1e30
#define VIOLATED 1e-9

/* Append row r of A (n columns) to the QP of `size` = n + 1 columns that has *m rows. */
static void add_row(int n, int r, const double *A, const double *soft, const double *lba,
                    double *a, double *upper, double *lower, int *sense, int *m) {
  const int size = n + 1;
  double *row = a + (size_t)(*m) * size;
  memcpy(row, A + (size_t)r * n, sizeof(double) * (size_t)n);
  row[n] = soft[r];
  lower[size + *m] = lba[r];
  upper[size + *m] = INF;
  sense[size + *m] = 0;
  ++*m;
}

/* DAQP's workspace kept across one agent QP's rounds (kept: the five functions, in the order
 * of the file's head comment). */
typedef struct {
  void *const *kept;
  DAQPWorkspace work;
  int live;     /* work holds a set-up workspace */
  int capacity; /* rows (bounds included) its m-sized arrays hold */
} Session;

static void session_end(Session *s) {
  if (!s->live) return;
  ((daqp_free_t)s->kept[3])(&s->work);
  ((daqp_free_t)s->kept[4])(&s->work);
  s->live = 0;
}

/* Set up DAQP's workspace for qp and solve it, as daqp_quadprog does, keeping the workspace. */
static void session_start(Session *s, DAQPResult *result, DAQPProblem *qp) {
  session_end(s);
  s->work.settings = NULL;
  const int flag = ((daqp_setup_t)s->kept[0])(qp, &s->work, &result->setup_time,
                                              UPDATE_UNCONSTRAINED | UPDATE_ELIMINATE);
  result->exitflag = flag;
  if (flag < 0) return;
  s->live = 1;
  s->capacity = qp->m;
  ((daqp_solve_t)s->kept[1])(result, &s->work);
}

static int grow(void **p, size_t bytes) {
  void *q = realloc(*p, bytes);
  if (q == NULL) return 0;
  *p = q;
  return 1;
}

/* Append the rows work->m .. qp->m - 1 of qp (the same H, f and bounds as the workspace's
 * problem) to the kept workspace: their rows of M, their scaling and sense, and d. Returns 0,
 * with the workspace as it was, when it is in a state this does not cover (an equality
 * elimination, branch and bound, an AVI, a hierarchy, proximal directions, an unconstrained
 * optimum or a pending update, a new row that is zero or an equality): the caller then sets
 * the QP up afresh. */
static int append_rows(Session *s, DAQPProblem *qp, int capacity) {
  DAQPWorkspace *w = &s->work;
  const int n = w->n, ms = w->ms, old = w->m;
  if (!s->live || w->eq != NULL || w->bnb != NULL || w->avi != NULL || w->hierarchy != NULL ||
      w->n_prox != 0 || w->Rinv == NULL || w->v == NULL || w->scaling == NULL ||
      w->rho_ls != NULL || qp->n != n || qp->ms != ms || qp->m <= old || qp->m > capacity)
    return 0;
  if ((w->state & (STATE_PENDING | STATE_UNCONSTRAINED | STATE_CHOLESKY_PENDING |
                   STATE_PRESOLVED)) != 0 ||
      !(w->state & STATE_RINV_NORMALIZED))
    return 0;
  const double zero_tol = w->settings[SETTINGS_ZERO_TOL];
  for (int i = old; i < qp->m; ++i)
    if (qp->bupper[i] - qp->blower[i] < zero_tol || qp->sense[i] != 0) return 0;
  if (s->capacity < capacity) {
    const size_t rows = (size_t)(capacity - ms), all = (size_t)capacity;
    if (!grow((void **)&w->M, sizeof(double) * rows * (size_t)n) ||
        !grow((void **)&w->Mu, sizeof(double) * rows) ||
        !grow((void **)&w->dupper, sizeof(double) * all) ||
        !grow((void **)&w->dlower, sizeof(double) * all) ||
        !grow((void **)&w->sense, sizeof(int) * all) ||
        !grow((void **)&w->scaling, sizeof(double) * all))
      return 0;
    s->capacity = capacity;
  }
  for (int i = old; i < qp->m; ++i) {
    const double *a = qp->A + (size_t)(i - ms) * n;
    double *row = w->M + (size_t)(i - ms) * n;
    /* daqp_update_M with Rinv normalised: the bounds' scaling undone, then a Rinv, summed
     * along Rinv's rows (packed upper triangular, row-major), which the compiler vectorises */
    memset(row, 0, sizeof(double) * (size_t)n);
    for (int j = 0; j < n; ++j) {
      const double t = j < ms ? a[j] / w->scaling[j] : a[j];
      if (t == 0.0) continue;
      const double *r = w->Rinv + R_OFFSET(j, n);
      for (int k = j; k < n; ++k) row[k] += t * r[k];
    }
    double norm = 0.0;
    for (int j = 0; j < n; ++j) norm += row[j] * row[j];
    if (norm < zero_tol) return 0; /* the rows past old are not in the problem yet */
    const double scaling = 1 / sqrt(norm);
    for (int j = 0; j < n; ++j) row[j] *= scaling;
    w->scaling[i] = scaling;
    w->sense[i] = qp->sense[i];
  }
  w->qp = qp;
  w->m = qp->m;
  ((daqp_update_d_t)s->kept[2])(w, qp->bupper, qp->blower); /* also drops reuse_ind */
  return 1;
}

/* One DAQP call of a loop: a fresh daqp_quadprog without kept, else the repair's rows
 * appended to the kept workspace, or (the first round, or a state append_rows leaves out) a
 * fresh setup that is kept. */
static void daqp_round(Session *s, void *quadprog, DAQPResult *result, DAQPProblem *qp,
                       int capacity, int *kept_rounds) {
  if (s->kept == NULL) {
    ((daqp_quadprog_t)quadprog)(result, qp, NULL);
  } else if (append_rows(s, qp, capacity)) {
    ((daqp_solve_t)s->kept[1])(result, &s->work);
    ++*kept_rounds;
  } else {
    session_start(s, result, qp);
  }
}

/* Where an agent QP's rows come from. Dense (R = 0): every row is A's. Lazy, the rows of
 * cnmpc_rows_lazy (no dense corridor rows in A): a corridor row r < N R is built into the QP
 * from its normal and P_k (k = r / R, the stage's position sensitivities, 3 x n) when the QP
 * takes it, first or in a repair (the products of cnmpc_rows, so the same row), and the rows
 * not in the QP are checked as normal_r . (P_k du) instead of A_r du; the terminal rows are
 * A's. dp: work of 3 N doubles. */
typedef struct {
  int N;
  int R;
  const double *P;
  const double *normals;
  double *dp;
} RowSource;

static int is_lazy(const RowSource *src, int r) { return r < src->N * src->R; }

/* dp = P_k du for every stage k (the lazy rows' position changes). */
static void position_change(const RowSource *src, int n, const double *du) {
  for (int k = 0; k < src->N; ++k) {
    const int width = NU * (k + 1);
    for (int j = 0; j < 3; ++j) {
      const double *Pk = src->P + ((size_t)k * 3 + j) * n;
      double v = 0.0;
      for (int c = 0; c < width; ++c) v += Pk[c] * du[c];
      src->dp[3 * k + j] = v;
    }
  }
}

/* Row r's value at the step du: A_r du, or for a lazy row normal_r . (P_k du). */
static double row_value(const RowSource *src, int n, int r, const double *A, const double *du) {
  if (is_lazy(src, r)) {
    const double *nr = src->normals + (size_t)r * 3;
    const double *d = src->dp + 3 * (r / src->R);
    return nr[0] * d[0] + nr[1] * d[1] + nr[2] * d[2];
  }
  const double *Ar = A + (size_t)r * n;
  double value = 0.0;
  for (int i = 0; i < n; ++i) value += Ar[i] * du[i];
  return value;
}

/* Append row r to the QP: A's row, or a lazy row built from its normal and P_k. */
static void take_row(const RowSource *src, int n, int r, const double *A, const double *soft,
                     const double *lba, double *a, double *upper, double *lower, int *sense,
                     int *m) {
  if (!is_lazy(src, r)) {
    add_row(n, r, A, soft, lba, a, upper, lower, sense, m);
    return;
  }
  const int size = n + 1, k = r / src->R, width = NU * (k + 1);
  const double *nr = src->normals + (size_t)r * 3;
  const double *Pk = src->P + (size_t)k * 3 * n;
  double *row = a + (size_t)(*m) * size;
  for (int c = 0; c < width; ++c) row[c] = nr[0] * Pk[c] + nr[1] * Pk[n + c] + nr[2] * Pk[2 * n + c];
  for (int c = width; c < n; ++c) row[c] = 0.0;
  row[n] = soft[r];
  lower[size + *m] = lba[r];
  upper[size + *m] = INF;
  sense[size + *m] = 0;
  ++*m;
}

/* The loop of both entry points below, with its rows from src. */
static int agent_qp_loop(const RowSource *src, void *quadprog, void *const *kept, int n,
                         int rows, int max_repairs, const double *H, const double *g,
                         const double *A, const double *soft, const double *lba,
                         const unsigned char *real, const unsigned char *active,
                         const double *lbx, const double *ubx, double slack_linear,
                         double slack_quadratic, double *h, double *f, double *a,
                         double *upper, double *lower, int *sense, double *x, double *lam,
                         unsigned char *inside, double *du, int *calls, int *iterations,
                         int *kept_rounds) {
  const int size = n + 1;
  int m = 0;
  memset(h, 0, sizeof(double) * (size_t)size * size);
  for (int i = 0; i < n; ++i) {
    memcpy(h + (size_t)i * size, H + (size_t)i * n, sizeof(double) * (size_t)n);
    f[i] = g[i];
    lower[i] = lbx[i];
    upper[i] = ubx[i];
    sense[i] = 0;
  }
  h[(size_t)n * size + n] = slack_quadratic;
  f[n] = slack_linear;
  lower[n] = 0.0;
  upper[n] = INF;
  sense[n] = 0;
  for (int r = 0; r < rows; ++r) {
    inside[r] = active[r] ? 1 : 0;
    if (inside[r]) take_row(src, n, r, A, soft, lba, a, upper, lower, sense, &m);
  }
  Session session = {kept, {0}, 0, 0};
  DAQPProblem problem = {size, size, size, h, f, a, upper, lower, sense, NULL, 0, 0};
  int solved = 0;
  for (int repair = 0; repair <= max_repairs; ++repair) {
    problem.m = size + m;
    DAQPResult result = {x, lam, 0.0, 0.0, 0, 0, 0, 0.0, 0.0};
    daqp_round(&session, quadprog, &result, &problem, size + rows, kept_rounds);
    ++*calls;
    *iterations += result.iter;
    if (result.exitflag != 1) break;
    int finite = 1;
    for (int i = 0; i < n; ++i) {
      finite = finite && isfinite(x[i]);
      du[i] = x[i] < lbx[i] ? lbx[i] : (x[i] > ubx[i] ? ubx[i] : x[i]);
    }
    if (!finite) break;
    if (src->R > 0) position_change(src, n, du);
    int missed = 0;
    for (int r = 0; r < rows && !missed; ++r) {
      if (!real[r] || inside[r]) continue;
      missed = row_value(src, n, r, A, du) < lba[r] - VIOLATED;
    }
    if (!missed) {
      solved = 1;
      break;
    }
    for (int i = 0; i < size + m; ++i)
      sense[i] = lam[i] > 0.0 ? ACTIVE : (lam[i] < 0.0 ? ACTIVE | LOWER : 0);
    const int everything = repair == max_repairs - 1;
    for (int r = 0; r < rows; ++r) {
      if (!real[r] || inside[r]) continue;
      if (everything || row_value(src, n, r, A, du) < lba[r] - VIOLATED) {
        inside[r] = 1;
        take_row(src, n, r, A, soft, lba, a, upper, lower, sense, &m);
      }
    }
  }
  session_end(&session);
  return solved;
}

/* Returns 1 with the step in du, 0 when DAQP failed or rows were still violated after the
 * last round. H: n x n, g: n, A: rows x n (row-major), soft, lba: rows; real, active: rows
 * (0/1); lbx, ubx: n. Work (sizes with size = n + 1): h size^2, f size, a rows x size,
 * upper, lower, lam (size + rows) doubles, sense (size + rows) ints, x size, inside rows.
 * calls and iterations count DAQP's calls and iterations, kept_rounds the repairs solved in
 * the kept workspace. quadprog: daqp_quadprog; kept: NULL
 * (a fresh daqp_quadprog per round) or the five functions that keep the workspace. */
int cnmpc_agent_qp(void *quadprog, void *const *kept, int n, int rows, int max_repairs,
                   const double *H, const double *g, const double *A, const double *soft,
                   const double *lba, const unsigned char *real, const unsigned char *active,
                   const double *lbx, const double *ubx, double slack_linear,
                   double slack_quadratic, double *h, double *f, double *a, double *upper,
                   double *lower, int *sense, double *x, double *lam, unsigned char *inside,
                   double *du, int *calls, int *iterations, int *kept_rounds) {
  const RowSource dense = {0, 0, NULL, NULL, NULL};
  return agent_qp_loop(&dense, quadprog, kept, n, rows, max_repairs, H, g, A, soft, lba, real,
                       active, lbx, ubx, slack_linear, slack_quadratic, h, f, a, upper, lower,
                       sense, x, lam, inside, du, calls, iterations, kept_rounds);
}

/* cnmpc_agent_qp with the rows of cnmpc_rows_lazy (see RowSource): N stages, R corridor rows
 * a stage, P the stages' position sensitivities (N x 3 x n), normals (N R x 3), dp work. */
int cnmpc_agent_qp_lazy(void *quadprog, void *const *kept, int n, int rows, int max_repairs,
                        const double *H, const double *g, const double *A, const double *soft,
                        const double *lba, const unsigned char *real,
                        const unsigned char *active, const double *lbx, const double *ubx,
                        double slack_linear, double slack_quadratic, double *h, double *f,
                        double *a, double *upper, double *lower, int *sense, double *x,
                        double *lam, unsigned char *inside, double *du, int *calls,
                        int *iterations, int *kept_rounds, int N, int R, const double *P,
                        const double *normals, double *dp) {
  const RowSource lazy = {N, R, P, normals, dp};
  return agent_qp_loop(&lazy, quadprog, kept, n, rows, max_repairs, H, g, A, soft, lba, real,
                       active, lbx, ubx, slack_linear, slack_quadratic, h, f, a, upper, lower,
                       sense, x, lam, inside, du, calls, iterations, kept_rounds);
}
