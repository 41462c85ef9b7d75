/* Condensed Gauss-Newton QPs of sqp-corridor's agents (cnmpc_node/assembly.py).
 *
 * From each agent's rollout (states x_1..x_N) and step Jacobians A_k = dF/dx, B_k = dF/du at
 * (x_k, u_k), which the compiled CasADi function rollout_jacobians_N returns, this writes the
 * QP of Eq. 6 in the input change dU (3N unknowns) and the sensitivities its rows need:
 *
 *   G_k = d x_{k+1} / dU = A_k G_{k-1} + [0 .. B_k .. 0]        (forward, columns < 3(k+1))
 *   S_i = Q G_i + A_{i+1}' S_{i+1},  H_ij = B_i' S_i[:, j]        (backward, lower blocks only)
 *   l_i = Q e_i + A_{i+1}' l_{i+1},  g_i  = B_i' l_i              (the adjoint, e_i = x_{i+1} - r_i)
 *
 * plus the input terms of Eq. 6 (rate against the last applied input, hover) and the constant
 * part of the Hessian, which the caller passes. No model appears here: the model is CasADi's.
 * Layouts are those of the CasADi outputs and numpy arrays (see assembly.py).
 */
#include <string.h>

#define NX 8
#define NU 3

/* One agent. A: N blocks of 8x8 column-major; B: N blocks of 8x3 column-major; X: N x 8;
 * refs: N x 8; U: N x 3; u_prev: 3; q: 8; q_rate, q_hover, u_hover: 3 each; C: n x n.
 * Out: H n x n, g n, positions N x 3 x n, end 5 x n. Work: G N x 8 x n, S 2 x 8 x n. */
static void condense_one(int N, const double *A, const double *B, const double *X,
                         const double *refs, const double *U, const double *u_prev,
                         const double *q, const double *q_rate, const double *q_hover,
                         const double *u_hover, const double *C, double *H, double *g,
                         double *positions, double *end, double *G, double *S) {
  const int n = NU * N;
  memset(G, 0, sizeof(double) * (size_t)N * NX * n);
  for (int k = 0; k < N; ++k) {
    double *Gk = G + (size_t)k * NX * n;
    const double *Ak = A + (size_t)k * NX * NX;
    const double *Bk = B + (size_t)k * NX * NU;
    const int width = NU * k;
    if (k > 0) {
      const double *Gp = Gk - NX * n;
      for (int r = 0; r < NX; ++r) {
        double *row = Gk + r * n;
        for (int s = 0; s < NX; ++s) {
          const double a = Ak[s * NX + r];
          if (a == 0.0) continue;
          const double *from = Gp + s * n;
          for (int c = 0; c < width; ++c) row[c] += a * from[c];
        }
      }
    }
    for (int r = 0; r < NX; ++r)
      for (int c = 0; c < NU; ++c) Gk[r * n + width + c] = Bk[c * NX + r];
  }
  double *next = S, *current = S + NX * n;
  double adjoint[NX], previous[NX];
  for (int i = N - 1; i >= 0; --i) {
    const double *Gi = G + (size_t)i * NX * n;
    const double *Bi = B + (size_t)i * NX * NU;
    const int width = NU * (i + 1);
    for (int r = 0; r < NX; ++r) {
      double *row = current + r * n;
      const double qr = q[r];
      const double *from = Gi + r * n;
      for (int c = 0; c < width; ++c) row[c] = qr * from[c];
      adjoint[r] = qr * (X[i * NX + r] - refs[i * NX + r]);
    }
    if (i + 1 < N) {
      const double *An = A + (size_t)(i + 1) * NX * NX;
      for (int r = 0; r < NX; ++r) {
        double *row = current + r * n;
        for (int s = 0; s < NX; ++s) {
          const double a = An[r * NX + s]; /* (A_{i+1})[s][r] = A' [r][s] */
          if (a == 0.0) continue;
          const double *from = next + s * n;
          for (int c = 0; c < width; ++c) row[c] += a * from[c];
          adjoint[r] += a * previous[s];
        }
      }
    }
    for (int u = 0; u < NU; ++u) {
      double *row = H + (size_t)(NU * i + u) * n;
      for (int c = 0; c < width; ++c) row[c] = 0.0;
      double gu = 0.0;
      for (int s = 0; s < NX; ++s) {
        const double b = Bi[u * NX + s];
        if (b == 0.0) continue;
        const double *from = current + s * n;
        for (int c = 0; c < width; ++c) row[c] += b * from[c];
        gu += b * adjoint[s];
      }
      g[NU * i + u] = gu;
    }
    memcpy(previous, adjoint, sizeof adjoint);
    double *swap = next;
    next = current;
    current = swap;
  }
  for (int r = 0; r < n; ++r) {
    double *row = H + (size_t)r * n;
    const double *constant = C + (size_t)r * n;
    for (int c = 0; c < r; ++c) {
      const double value = 2.0 * row[c] + constant[c];
      row[c] = value;
      H[(size_t)c * n + r] = value;
    }
    row[r] = 2.0 * row[r] + constant[r];
  }
  for (int k = 0; k < N; ++k)
    for (int u = 0; u < NU; ++u) {
      const double before = k > 0 ? U[(k - 1) * NU + u] : u_prev[u];
      const double rate = U[k * NU + u] - before;
      const double rate_next = k + 1 < N ? U[(k + 1) * NU + u] - U[k * NU + u] : 0.0;
      const double input_part =
          q_rate[u] * (rate - rate_next) + q_hover[u] * (U[k * NU + u] - u_hover[u]);
      g[k * NU + u] = 2.0 * (g[k * NU + u] + input_part);
    }
  for (int k = 0; k < N; ++k)
    memcpy(positions + (size_t)k * 3 * n, G + (size_t)k * NX * n, sizeof(double) * 3 * n);
  memcpy(end, G + (size_t)(N - 1) * NX * n + 3 * n, sizeof(double) * 5 * n);
}

/* Every agent in turn; arrays are the per-agent ones above, stacked (agents first). The
 * weights (q 8, q_rate 3, q_hover 3, u_hover 3) and C are shared. Work: N*8*n + 2*8*n. */
void cnmpc_condense(int agents, int N, const double *A, const double *B, const double *X,
                    const double *refs, const double *U, const double *u_prev,
                    const double *weights, const double *C, double *H, double *g,
                    double *positions, double *end, double *work) {
  const int n = NU * N;
  double *G = work, *S = work + (size_t)N * NX * n;
  for (int a = 0; a < agents; ++a)
    condense_one(N, A + (size_t)a * N * NX * NX, B + (size_t)a * N * NX * NU,
                 X + (size_t)a * N * NX, refs + (size_t)a * N * NX, U + (size_t)a * N * NU,
                 u_prev + a * NU, weights, weights + NX, weights + NX + NU,
                 weights + NX + 2 * NU, C, H + (size_t)a * n * n, g + (size_t)a * n,
                 positions + (size_t)a * N * 3 * n, end + (size_t)a * 5 * n, G, S);
}

/* The loop of cnmpc_rows and cnmpc_rows_lazy: with normals NULL the dense corridor rows go
 * into A, else only each corridor row's signed normal goes into normals. */
static void corridor_rows(int agents, int N, int K, int pairs, const double *planes,
                          const long *first, const long *ids, const long *slots,
                          const double *radius, const double *X, const double *positions,
                          const double *end, double buffer, double tolerance, double *A,
                          double *lba, double *slack, unsigned char *exists, double *normals) {
  const int n = NU * N, R = 2 * K, m = N * R + 2 * (NX - 3);
  for (int a = 0; a < agents; ++a) {
    double *Aa = A + (size_t)a * m * n;
    double *lba_a = lba + (size_t)a * m, *slack_a = slack + (size_t)a * m;
    unsigned char *exists_a = exists + (size_t)a * m;
    const double *Xa = X + (size_t)a * N * NX;
    for (int k = 0; k < N; ++k) {
      const double *P = positions + ((size_t)a * N + k) * 3 * n;
      const double *p = Xa + k * NX;
      const int width = NU * (k + 1);
      for (int r = 0; r < R; ++r) {
        const int left = r >= K, interval = k + left;
        const long pair = slots[(size_t)a * K + (left ? r - K : r)];
        double row[4] = {0.0, 0.0, 0.0, -1.0};
        if (pair >= 0 && interval < N) {
          const double *plane = planes + ((size_t)interval * pairs + pair) * 5;
          const double sign = first[pair] == ids[a] ? 1.0 : -1.0;
          const double half = radius[(size_t)interval * pairs + pair] / 2;
          row[0] = plane[0] * sign;
          row[1] = plane[1] * sign;
          row[2] = plane[2] * sign;
          row[3] = plane[left ? 3 : 4] * sign + half;
        }
        const int at = k * R + r;
        if (normals == NULL) {
          double *out = Aa + (size_t)at * n;
          for (int c = 0; c < width; ++c)
            out[c] = row[0] * P[c] + row[1] * P[n + c] + row[2] * P[2 * n + c];
          for (int c = width; c < n; ++c) out[c] = 0.0;
        } else {
          double *normal = normals + ((size_t)a * m + at) * 3;
          normal[0] = row[0];
          normal[1] = row[1];
          normal[2] = row[2];
        }
        const double s = row[0] * p[0] + row[1] * p[1] + row[2] * p[2] - row[3];
        const double target = s < 0.0 ? 0.0 : (s > buffer ? buffer : s);
        slack_a[at] = s;
        lba_a[at] = target - s;
        exists_a[at] = row[0] != 0.0 || row[1] != 0.0 || row[2] != 0.0;
      }
    }
    const double *E = end + (size_t)a * (NX - 3) * n;
    const double *x_end = Xa + (N - 1) * NX + 3;
    for (int i = 0; i < NX - 3; ++i) {
      const int low = N * R + i, high = N * R + (NX - 3) + i;
      for (int c = 0; c < n; ++c) {
        Aa[(size_t)low * n + c] = E[i * n + c];
        Aa[(size_t)high * n + c] = -E[i * n + c];
      }
      slack_a[low] = tolerance + x_end[i];
      slack_a[high] = tolerance - x_end[i];
      lba_a[low] = -slack_a[low];
      lba_a[high] = -slack_a[high];
      exists_a[low] = exists_a[high] = 1;
    }
  }
}

/* The agents' corridor rows (separation.corridor_rows) and terminal rows, linearised around
 * their rollouts (condensed.linearised_rows), from the pair planes N x pairs x 5. ids: the
 * agents solved (agents of them); first: each pair's first agent; slots: per solved agent its
 * K pair indices (-1: none); radius N x pairs; X agents x N x 8 (states 1..N); positions
 * agents x N x 3 x n, end agents x 5 x n (cnmpc_condense's outputs). Stage k's rows are the
 * right ends of interval k-1's planes, then the left ends of interval k's (none after N).
 * Out per agent: A (2 N K + 10) x n, lba, slack (2 N K + 10) and exists (0/1). */
void cnmpc_rows(int agents, int N, int K, int pairs, const double *planes, const long *first,
                const long *ids, const long *slots, const double *radius, const double *X,
                const double *positions, const double *end, double buffer, double tolerance,
                double *A, double *lba, double *slack, unsigned char *exists) {
  corridor_rows(agents, N, K, pairs, planes, first, ids, slots, radius, X, positions, end,
                buffer, tolerance, A, lba, slack, exists, NULL);
}

/* cnmpc_rows without the dense corridor rows (the terminal rows are written): agentqp.c's
 * cnmpc_agent_qp_lazy builds a corridor row into the QP from its normal and the stage's
 * position sensitivities when the QP takes it (with the products above: the same row) and
 * checks the others from the agent's position changes, so a row the QP never takes is never
 * built and none is written twice. The arguments of cnmpc_rows and normals,
 * (2 N K + 10) x 3 per agent: each corridor row's signed normal. */
void cnmpc_rows_lazy(int agents, int N, int K, int pairs, const double *planes, const long *first,
                     const long *ids, const long *slots, const double *radius, const double *X,
                     const double *positions, const double *end, double buffer, double tolerance,
                     double *A, double *lba, double *slack, unsigned char *exists,
                     double *normals) {
  corridor_rows(agents, N, K, pairs, planes, first, ids, slots, radius, X, positions, end,
                buffer, tolerance, A, lba, slack, exists, normals);
}

/* separation.split_planes: one plane per sample interval and pair, n (unit) and the offsets
 * of the pair's middle at both ends. states (N+1) x agents x 8; first, second: the pairs'
 * agents; d_goal pairs x 3; radius N x pairs; out N x pairs x 5. The constants are
 * separation.py's (passed in, so that they are written once). */
#include <math.h>

static double dot3(const double *a, const double *b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

void cnmpc_planes(int N, int agents, int pairs, const double *states, const long *first,
                  const long *second, const double *d_goal, const double *radius,
                  double tie_break, double ramp_intervals, double tie_range, double behind,
                  double vertical_blend, double eps, double flat_below, double *out) {
  for (int k = 0; k < N; ++k) {
    const double ramp = fmin(k / ramp_intervals, 1.0);
    for (int q = 0; q < pairs; ++q) {
      const double *pi0 = states + ((size_t)k * agents + first[q]) * NX;
      const double *pl0 = states + ((size_t)k * agents + second[q]) * NX;
      const double *pi1 = pi0 + (size_t)agents * NX, *pl1 = pl0 + (size_t)agents * NX;
      double d0[3], d1[3], ab[3], n[3];
      for (int j = 0; j < 3; ++j) {
        d0[j] = pi0[j] - pl0[j];
        d1[j] = pi1[j] - pl1[j];
        ab[j] = d1[j] - d0[j];
      }
      double s = -dot3(d0, ab) / fmax(dot3(ab, ab), eps);
      s = s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
      double closest[3];
      for (int j = 0; j < 3; ++j) closest[j] = ab[j] * s + d0[j];
      const double norm = sqrt(dot3(closest, closest));
      if (norm <= flat_below) {
        const double side[3] = {ab[1], -ab[0], 0.0};
        const double length = sqrt(dot3(side, side));
        for (int j = 0; j < 3; ++j)
          n[j] = length > eps ? side[j] / fmax(length, eps) : (j == 0 ? 1.0 : 0.0);
      } else {
        for (int j = 0; j < 3; ++j) n[j] = closest[j] / fmax(norm, eps);
      }
      const int near = norm < radius[(size_t)k * pairs + q] + tie_range;
      const int goal_behind = dot3(n, d_goal + (size_t)q * 3) < behind;
      const double turn = near && goal_behind ? tie_break * ramp : 0.0;
      if (turn != 0.0) {
        const double horizontal[3] = {-n[1], n[0], 0.0};
        double weight = 1.0 - sqrt(dot3(horizontal, horizontal)) / vertical_blend;
        weight = weight < 0.0 ? 0.0 : (weight > 1.0 ? 1.0 : weight);
        const double side = (n[2] >= 0.0 ? 1.0 : -1.0) * weight;
        double raw[3] = {horizontal[0] + side, horizontal[1], horizontal[2]};
        const double along = dot3(raw, n);
        for (int j = 0; j < 3; ++j) raw[j] = raw[j] - along * n[j];
        const double length = sqrt(dot3(raw, raw));
        double direction[3];
        for (int j = 0; j < 3; ++j)
          direction[j] = length > eps ? raw[j] / fmax(length, eps) : (j == 1 ? 1.0 : 0.0);
        const double c = cos(turn), sn = sin(turn);
        double m[3];
        for (int j = 0; j < 3; ++j) m[j] = c * n[j] + sn * direction[j];
        const double m_length = sqrt(dot3(m, m));
        for (int j = 0; j < 3; ++j) n[j] = m[j] / m_length;
      }
      double middle0[3], middle1[3];
      for (int j = 0; j < 3; ++j) {
        middle0[j] = (pi0[j] + pl0[j]) * 0.5;
        middle1[j] = (pi1[j] + pl1[j]) * 0.5;
      }
      double *plane = out + ((size_t)k * pairs + q) * 5;
      plane[0] = n[0];
      plane[1] = n[1];
      plane[2] = n[2];
      plane[3] = dot3(n, middle0);
      plane[4] = dot3(n, middle1);
    }
  }
}

/* sqp.CorridorSqp.is_safe: every state finite and every pair's relative chord between
 * samples at least radius - tolerance from the origin (separation.stagewise_clearance).
 * states (N+1) x agents x 8, radius N x pairs. Returns 1 when safe. */
int cnmpc_safe(int N, int agents, int pairs, const double *states, const long *first,
               const long *second, const double *radius, double tolerance, double eps) {
  for (size_t i = 0; i < (size_t)(N + 1) * agents * NX; ++i)
    if (!isfinite(states[i])) return 0;
  for (int k = 0; k < N; ++k)
    for (int q = 0; q < pairs; ++q) {
      const double *pi0 = states + ((size_t)k * agents + first[q]) * NX;
      const double *pl0 = states + ((size_t)k * agents + second[q]) * NX;
      const double *pi1 = pi0 + (size_t)agents * NX, *pl1 = pl0 + (size_t)agents * NX;
      double d0[3], ab[3], closest[3];
      for (int j = 0; j < 3; ++j) {
        d0[j] = pi0[j] - pl0[j];
        ab[j] = (pi1[j] - pl1[j]) - d0[j];
      }
      double s = -dot3(d0, ab) / fmax(dot3(ab, ab), eps);
      s = s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
      for (int j = 0; j < 3; ++j) closest[j] = ab[j] * s + d0[j];
      if (!(sqrt(dot3(closest, closest)) >= radius[(size_t)k * pairs + q] - tolerance)) return 0;
    }
  return 1;
}

/* condensed.agent_costs: Eq. 6 of each agent. states (N+1) x agents x 8, inputs and refs
 * N x agents x 3 and 8 (stage first, as the solver holds them), u_prev agents x 3, weights as
 * cnmpc_condense's. */
void cnmpc_costs(int agents, int N, const double *states, const double *inputs,
                 const double *refs, const double *u_prev, const double *weights,
                 double *out) {
  const double *q = weights, *q_rate = weights + NX, *q_hover = weights + NX + NU;
  const double *u_hover = weights + NX + 2 * NU;
  for (int a = 0; a < agents; ++a) {
    double tracking = 0.0, rate = 0.0, hover = 0.0;
    for (int k = 0; k < N; ++k) {
      const double *x = states + ((size_t)(k + 1) * agents + a) * NX;
      const double *r = refs + ((size_t)k * agents + a) * NX;
      for (int s = 0; s < NX; ++s) tracking += q[s] * (x[s] - r[s]) * (x[s] - r[s]);
      const double *u = inputs + ((size_t)k * agents + a) * NU;
      const double *before = k > 0 ? u - (size_t)agents * NU : u_prev + a * NU;
      for (int i = 0; i < NU; ++i) {
        const double step = u[i] - before[i], off = u[i] - u_hover[i];
        rate += q_rate[i] * step * step;
        hover += q_hover[i] * off * off;
      }
    }
    out[a] = tracking + rate + hover;
  }
}

/* The rest of one sqp-corridor iteration around the agents' QPs (sqp.CorridorSqp._step and
 * _adapt_trust), which in numpy is some thirty operations on small arrays. Every value is
 * the one numpy computes, by the same IEEE operation (a subtraction, a product, a
 * comparison), so the plans are numpy's to the bit; MAX and MIN are numpy's maximum and
 * minimum (a NaN operand gives NaN). Built without -march, gcc contracts nothing into FMAs. */
#define NP_MAX(a, b) (((a) >= (b) || (a) != (a)) ? (a) : (b))
#define NP_MIN(a, b) (((a) <= (b) || (a) != (a)) ? (a) : (b))

/* The QPs' bounds in dU for the movers ids (movers of the agents): U = the movers' inputs
 * (inputs N x agents x 3) as movers x n, stage first; lbx = max(lower - U, -trust * scale[id]),
 * ubx = max(min(upper - U, trust * scale[id]), lbx) (trust, lower, upper: n). */
void cnmpc_bounds(int movers, int agents, int N, const long *ids, const double *inputs,
                  const double *trust, const double *scale, const double *lower,
                  const double *upper, double *U, double *lbx, double *ubx) {
  const int n = NU * N;
  for (int j = 0; j < movers; ++j) {
    const long id = ids[j];
    const double s = scale[id];
    double *Uj = U + (size_t)j * n, *lo = lbx + (size_t)j * n, *hi = ubx + (size_t)j * n;
    for (int k = 0; k < N; ++k)
      for (int i = 0; i < NU; ++i) Uj[k * NU + i] = inputs[((size_t)k * agents + id) * NU + i];
    for (int c = 0; c < n; ++c) {
      const double t = trust[c] * s;
      const double low = NP_MAX(lower[c] - Uj[c], -t);
      const double high = NP_MIN(upper[c] - Uj[c], t);
      lo[c] = low;
      hi[c] = NP_MAX(high, low);
    }
  }
}

/* Which of count rows share the slack (soft = 1.0 where slack < -soft_below) and which
 * start in the QP (first where real and slack < active_slack). */
void cnmpc_masks(long count, const double *slack, const unsigned char *real, double soft_below,
                 double active_slack, double *soft, unsigned char *first) {
  for (long r = 0; r < count; ++r) {
    soft[r] = slack[r] < -soft_below ? 1.0 : 0.0;
    first[r] = real[r] && slack[r] < active_slack;
  }
}

/* The next inputs (N x agents x 3): inputs, with the movers' U + dU (movers x n, stage first). */
void cnmpc_step_inputs(int movers, int agents, int N, const long *ids, const double *inputs,
                       const double *U, const double *dU, double *out) {
  const int n = NU * N;
  memcpy(out, inputs, sizeof(double) * (size_t)N * agents * NU);
  for (int j = 0; j < movers; ++j)
    for (int k = 0; k < N; ++k)
      for (int i = 0; i < NU; ++i) {
        const int c = k * NU + i;
        out[((size_t)k * agents + ids[j]) * NU + i] = U[(size_t)j * n + c] + dU[(size_t)j * n + c];
      }
}

/* The trust regions' factors (sqp.CorridorSqp._adapt_trust): from the agents' costs before
 * and after (cnmpc_costs) and the QPs' predicted changes, halve where the rollout disagrees by
 * more than half the predicted change, double where by less than a tenth; scale (agents) is
 * updated in place and kept within [smallest, largest]. */
void cnmpc_trust(int agents, int N, const double *states, const double *inputs,
                 const double *new_states, const double *new_inputs, const double *refs,
                 const double *u_prev, const double *weights, const double *predicted,
                 double smallest, double largest, double *before, double *after,
                 double *scale) {
  cnmpc_costs(agents, N, states, inputs, refs, u_prev, weights, before);
  cnmpc_costs(agents, N, new_states, new_inputs, refs, u_prev, weights, after);
  for (int a = 0; a < agents; ++a) {
    const double change = fabs(predicted[a]) + 1e-6 * (1.0 + before[a]);
    const double mismatch = fabs(after[a] - before[a] - predicted[a]);
    const double factor = mismatch > 0.5 * change ? 0.5 : (mismatch < 0.1 * change ? 2.0 : 1.0);
    const double scaled = scale[a] * factor;
    scale[a] = NP_MIN(NP_MAX(scaled, smallest), largest);
  }
}
