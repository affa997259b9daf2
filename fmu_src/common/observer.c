/* The bench-sensing state observer of observer.h. The gain is Ackermann's formula for the
 * current estimator, L = phi(Ad) O^-1 e_4 with O = [C Ad; C Ad^2; C Ad^3; C Ad^4] and
 * phi(z) = (z - rho)^4, which puts the eigenvalues of (I - L C) Ad at rho = exp(-w0 Ts). */
#include <math.h>
#include <string.h>

#include "observer.h"

/* not plain N: sources/all.c puts every file in one scope, where a model's own N would shadow it */
enum { OBS_N = OBSERVER_ORDER };

/* Not const-qualified: ISO C before C2X refuses double[OBS_N][OBS_N] as const double (*)[OBS_N]. */
static void mat_mul(double a[OBS_N][OBS_N], double b[OBS_N][OBS_N], double out[OBS_N][OBS_N]) {
    double r[OBS_N][OBS_N];
    for (int i = 0; i < OBS_N; i++)
        for (int j = 0; j < OBS_N; j++) {
            double sum = 0.0;
            for (int k = 0; k < OBS_N; k++) sum += a[i][k] * b[k][j];
            r[i][j] = sum;
        }
    memcpy(out, r, sizeof r);
}

/* Solves O x = rhs by Gaussian elimination with partial pivoting; -1 if O is singular. */
static int solve(double O[OBS_N][OBS_N], double rhs[OBS_N], double x[OBS_N]) {
    for (int c = 0; c < OBS_N; c++) {
        int p = c;
        for (int r = c + 1; r < OBS_N; r++)
            if (fabs(O[r][c]) > fabs(O[p][c])) p = r;
        if (O[p][c] == 0.0) return -1;
        for (int k = 0; k < OBS_N; k++) {
            double t = O[c][k];
            O[c][k] = O[p][k];
            O[p][k] = t;
        }
        double t = rhs[c];
        rhs[c] = rhs[p];
        rhs[p] = t;
        for (int r = c + 1; r < OBS_N; r++) {
            double f = O[r][c] / O[c][c];
            for (int k = c; k < OBS_N; k++) O[r][k] -= f * O[c][k];
            rhs[r] -= f * rhs[c];
        }
    }
    for (int r = OBS_N - 1; r >= 0; r--) {
        double sum = rhs[r];
        for (int k = r + 1; k < OBS_N; k++) sum -= O[r][k] * x[k];
        x[r] = sum / O[r][r];
    }
    return 0;
}

int observer_init(Observer *obs, double w0, double Ts, int input_level) {
    const double rho = exp(-w0 * Ts);
    if (!(w0 > 0.0) || !(Ts > 0.0) || !(rho > 0.0) || input_level < 2 || input_level > OBS_N) return -1;
    memset(obs, 0, sizeof *obs);
    obs->input_level = input_level;
    /* exp(A Ts) of the chain: Ts^(j-i)/(j-i)!; the input of z_m held over Ts: Ts^(m-i)/(m-i)! */
    for (int i = 0; i < OBS_N; i++) {
        double term = 1.0;
        for (int j = i; j < OBS_N; j++) {
            obs->Ad[i][j] = term;
            term = term * Ts / (double)(j - i + 1);
        }
        term = Ts;
        for (int k = input_level - 1; k > i; k--) term = term * Ts / (double)(input_level - k + 1);
        obs->Bd[i] = i < input_level ? term : 0.0;
    }
    /* O: row i is the first row of Ad^(i+1); phi(Ad) = (Ad - rho I)^4 */
    double power[OBS_N][OBS_N], O[OBS_N][OBS_N], shifted[OBS_N][OBS_N], phi[OBS_N][OBS_N];
    memcpy(power, obs->Ad, sizeof power);
    memcpy(shifted, obs->Ad, sizeof shifted);
    for (int i = 0; i < OBS_N; i++) shifted[i][i] -= rho;
    memcpy(phi, shifted, sizeof phi);
    for (int i = 0; i < OBS_N; i++) {
        memcpy(O[i], power[0], sizeof O[i]);
        mat_mul(power, obs->Ad, power);
        if (i > 0) mat_mul(phi, shifted, phi);
    }
    double e_n[OBS_N] = {0.0}, w[OBS_N];
    e_n[OBS_N - 1] = 1.0;
    if (solve(O, e_n, w) != 0) return -1;
    for (int i = 0; i < OBS_N; i++) {
        double sum = 0.0;
        for (int k = 0; k < OBS_N; k++) sum += phi[i][k] * w[k];
        obs->L[i] = sum;
    }
    return 0;
}

void observer_estimate(const Observer *obs, double y, double est[OBS_N]) {
    if (!obs->started) {  /* the first measurement: z1 = y, the derivatives zero */
        est[0] = y;
        for (int i = 1; i < OBS_N; i++) est[i] = 0.0;
        return;
    }
    const double innovation = y - obs->x[0];
    for (int i = 0; i < OBS_N; i++) est[i] = obs->x[i] + obs->L[i] * innovation;
}

void observer_correct(Observer *obs, double y) {
    observer_estimate(obs, y, obs->x);
    obs->started = 1;
}

void observer_predict(Observer *obs, double q) {
    double next[OBS_N];
    for (int i = 0; i < OBS_N; i++) {
        double sum = obs->Bd[i] * q;
        for (int j = i; j < OBS_N; j++) sum += obs->Ad[i][j] * obs->x[j];
        next[i] = sum;
    }
    memcpy(obs->x, next, sizeof next);
}
