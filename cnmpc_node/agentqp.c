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
 * DAQP's structs below are those of daqp 0.11's include/types.h and include/api.h (MIT
 * licence); agent_qp.py loads this kernel only with daqp 0.11 installed and passes the address
 * of its daqp_quadprog (the daqp package's extension exports DAQP's C API).
 */
#include <math.h>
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

typedef void (*daqp_quadprog_t)(DAQPResult *res, DAQPProblem *qp, void *settings);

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

/* Returns 1 with the step in du, 0 when DAQP failed or rows were still violated after the
 * last round. H: n x n, g: n, A: rows x n (row-major), soft, lba: rows; real, active: rows
 * (0/1); lbx, ubx: n. Work (sizes with size = n + 1): h size^2, f size, a rows x size,
 * upper, lower, lam (size + rows) doubles, sense (size + rows) ints, x size, inside rows.
 * calls and iterations count DAQP's calls and iterations. */
int cnmpc_agent_qp(void *quadprog, int n, int rows, int max_repairs, const double *H,
                   const double *g, const double *A, const double *soft, const double *lba,
                   const unsigned char *real, const unsigned char *active, const double *lbx,
                   const double *ubx, double slack_linear, double slack_quadratic, double *h,
                   double *f, double *a, double *upper, double *lower, int *sense, double *x,
                   double *lam, unsigned char *inside, double *du, int *calls, int *iterations) {
  const daqp_quadprog_t solve = (daqp_quadprog_t)quadprog;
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
    if (inside[r]) add_row(n, r, A, soft, lba, a, upper, lower, sense, &m);
  }
  for (int repair = 0; repair <= max_repairs; ++repair) {
    DAQPProblem problem = {size, size + m, size, h, f, a, upper, lower, sense, NULL, 0, 0};
    DAQPResult result = {x, lam, 0.0, 0.0, 0, 0, 0, 0.0, 0.0};
    solve(&result, &problem, NULL);
    ++*calls;
    *iterations += result.iter;
    if (result.exitflag != 1) return 0;
    for (int i = 0; i < n; ++i) {
      if (!isfinite(x[i])) return 0;
      du[i] = x[i] < lbx[i] ? lbx[i] : (x[i] > ubx[i] ? ubx[i] : x[i]);
    }
    int missed = 0;
    for (int r = 0; r < rows && !missed; ++r) {
      if (!real[r] || inside[r]) continue;
      const double *Ar = A + (size_t)r * n;
      double value = 0.0;
      for (int i = 0; i < n; ++i) value += Ar[i] * du[i];
      missed = value < lba[r] - VIOLATED;
    }
    if (!missed) return 1;
    for (int i = 0; i < size + m; ++i)
      sense[i] = lam[i] > 0.0 ? ACTIVE : (lam[i] < 0.0 ? ACTIVE | LOWER : 0);
    const int everything = repair == max_repairs - 1;
    for (int r = 0; r < rows; ++r) {
      if (!real[r] || inside[r]) continue;
      int add = everything;
      if (!add) {
        const double *Ar = A + (size_t)r * n;
        double value = 0.0;
        for (int i = 0; i < n; ++i) value += Ar[i] * du[i];
        add = value < lba[r] - VIOLATED;
      }
      if (add) {
        inside[r] = 1;
        add_row(n, r, A, soft, lba, a, upper, lower, sense, &m);
      }
    }
  }
  return 0;
}

/* cnmpc_agent_qp with the rows of cnmpc_rows_lazy (no dense corridor rows in A): a corridor
 * row r < N R is built into the QP from its normal and P_k (k = r / R, the stage's position
 * sensitivities, 3 x n) when the QP takes it, first or in a repair (the products of
 * cnmpc_rows, so the same row), and the rows not in the QP are checked as normal_r . (P_k du)
 * instead of A_r du; the terminal rows are A's. dp: work of 3 N doubles. */
static void position_change(int N, int n, const double *P, const double *du, double *dp) {
  for (int k = 0; k < N; ++k) {
    const int width = 3 * (k + 1);
    for (int j = 0; j < 3; ++j) {
      const double *Pk = P + ((size_t)k * 3 + j) * n;
      double v = 0.0;
      for (int c = 0; c < width; ++c) v += Pk[c] * du[c];
      dp[3 * k + j] = v;
    }
  }
}

static double lazy_value(int n, int N, int R, int r, const double *A, const double *normals,
                         const double *dp, const double *du) {
  if (r < N * R) {
    const double *nr = normals + (size_t)r * 3;
    const double *d = dp + 3 * (r / R);
    return nr[0] * d[0] + nr[1] * d[1] + nr[2] * d[2];
  }
  const double *Ar = A + (size_t)r * n;
  double value = 0.0;
  for (int i = 0; i < n; ++i) value += Ar[i] * du[i];
  return value;
}

static void add_lazy_row(int n, int N, int R, int r, const double *A, const double *P,
                         const double *normals, const double *soft, const double *lba,
                         double *a, double *upper, double *lower, int *sense, int *m) {
  if (r >= N * R) {
    add_row(n, r, A, soft, lba, a, upper, lower, sense, m);
    return;
  }
  const int size = n + 1, k = r / R, width = 3 * (k + 1);
  const double *nr = normals + (size_t)r * 3;
  const double *Pk = P + (size_t)k * 3 * n;
  double *row = a + (size_t)(*m) * size;
  for (int c = 0; c < width; ++c) row[c] = nr[0] * Pk[c] + nr[1] * Pk[n + c] + nr[2] * Pk[2 * n + c];
  for (int c = width; c < n; ++c) row[c] = 0.0;
  row[n] = soft[r];
  lower[size + *m] = lba[r];
  upper[size + *m] = INF;
  sense[size + *m] = 0;
  ++*m;
}

int cnmpc_agent_qp_lazy(void *quadprog, int n, int rows, int max_repairs, const double *H,
                        const double *g, const double *A, const double *soft, const double *lba,
                        const unsigned char *real, const unsigned char *active, const double *lbx,
                        const double *ubx, double slack_linear, double slack_quadratic,
                        double *h, double *f, double *a, double *upper, double *lower,
                        int *sense, double *x, double *lam, unsigned char *inside, double *du,
                        int *calls, int *iterations, int N, int R, const double *P,
                        const double *normals, double *dp) {
  const daqp_quadprog_t solve = (daqp_quadprog_t)quadprog;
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
    if (inside[r]) add_lazy_row(n, N, R, r, A, P, normals, soft, lba, a, upper, lower, sense, &m);
  }
  for (int repair = 0; repair <= max_repairs; ++repair) {
    DAQPProblem problem = {size, size + m, size, h, f, a, upper, lower, sense, NULL, 0, 0};
    DAQPResult result = {x, lam, 0.0, 0.0, 0, 0, 0, 0.0, 0.0};
    solve(&result, &problem, NULL);
    ++*calls;
    *iterations += result.iter;
    if (result.exitflag != 1) return 0;
    for (int i = 0; i < n; ++i) {
      if (!isfinite(x[i])) return 0;
      du[i] = x[i] < lbx[i] ? lbx[i] : (x[i] > ubx[i] ? ubx[i] : x[i]);
    }
    position_change(N, n, P, du, dp);
    int missed = 0;
    for (int r = 0; r < rows && !missed; ++r) {
      if (!real[r] || inside[r]) continue;
      missed = lazy_value(n, N, R, r, A, normals, dp, du) < lba[r] - VIOLATED;
    }
    if (!missed) return 1;
    for (int i = 0; i < size + m; ++i)
      sense[i] = lam[i] > 0.0 ? ACTIVE : (lam[i] < 0.0 ? ACTIVE | LOWER : 0);
    const int everything = repair == max_repairs - 1;
    for (int r = 0; r < rows; ++r) {
      if (!real[r] || inside[r]) continue;
      if (everything || lazy_value(n, N, R, r, A, normals, dp, du) < lba[r] - VIOLATED) {
        inside[r] = 1;
        add_lazy_row(n, N, R, r, A, P, normals, soft, lba, a, upper, lower, sense, &m);
      }
    }
  }
  return 0;
}
