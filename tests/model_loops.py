"""A study law in the loop with the linear model it is designed on (M a = F - b_v v - load,
F' = G u - K v; no friction, y exact), each step integrated exactly with u and the load held:
the closed-form check of study.friction_damping's and study.lqg_tracker's laws, and the soft start's
closed form they are checked against."""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from l1_pneumatic_cosim.study.friction_damping import ForceModel

#: the linear model the closed-form checks run the laws on (near the nominal plant's fit)
LINEAR_MODEL = ForceModel(M=17.0, b_v=150.0, G=480.0, K=22000.0)


def law_on_its_model(law, h: float, stop: float, model, amplitude: float = 0.05, w: float = 0.4 * np.pi,
                     feedthrough: bool = False, load: float = 0.0, area: float = 0.0045):
    """The law (a study.loops LoopController) from rest on y_ref = amplitude sin(w t), stepped as
    study.loops.run_loop does (u read before the controller's step; with feedthrough, after it), a
    constant load the law is not told of, the force F measured as p_P - p_N = F / area (p_N 0);
    returns t, y and y_ref."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, -model.b_v / model.M, 1.0 / model.M], [0.0, -model.K, 0.0]])
    aug = np.zeros((5, 5))
    aug[:3, :3], aug[:3, 3], aug[1, 4] = A, (0.0, 0.0, model.G), -1.0 / model.M
    Phi = expm(aug * h)                          # [y, v, F; u; load] over one step, u and the load held
    x = np.zeros(3)                              # y, v, F: at rest, no pressure force yet against the load
    n = int(round(stop / h))
    t = np.arange(n + 1) * h
    y = np.empty(n + 1)
    for k in range(n + 1):
        y[k] = x[0]
        tk = t[k]
        inputs = {"y_ref": amplitude * np.sin(w * tk), "y_ref_d": amplitude * w * np.cos(w * tk),
                  "y_ref_dd": -amplitude * w ** 2 * np.sin(w * tk), "y_ref_ddd": -amplitude * w ** 3 * np.cos(w * tk),
                  "y": x[0], "v": x[1], "a": (x[2] - model.b_v * x[1] - load) / model.M, "p_P": x[2] / area, "p_N": 0.0}
        if feedthrough:
            law.do_step(h, inputs)
        u = law.u
        x = (Phi @ np.concatenate([x, [u, load]]))[:3]
        if not feedthrough:
            law.do_step(h, inputs)
    return t, y, amplitude * np.sin(w * t)


def soft_start_closed_form(eps0, t, p):
    """eps(t) of eps''' + 3 p eps'' + 3 p^2 eps' + p^3 eps = 0: e^(-p t) (c0 + c1 t + c2 t^2)."""
    e0, e1, e2 = eps0
    c0, c1, c2 = e0, e1 + p * e0, (e2 + 2 * p * e1 + p * p * e0) / 2
    return np.exp(-p * t) * (c0 + c1 * t + c2 * t * t)
