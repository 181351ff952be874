"""A user's 2-gain family as a plain factory (no calib base class): a discrete first-order plant
y+ = a y + b u under a PI loop with gains Kp, Ki, a unit step, cost mean |e| + 1e-3 mean u^2 over
300 samples (1000 when the loop diverges). It measures stage 3 with two hyperparameters
(calib.staged.LOCAL_GLIS_MAX_DIM):

    PYTHONPATH=bench calib benchmark family --problem pi_factory:make -o runs/pi-factory --test-plants 24
    python bench/rerun_meta_glis.py runs/pi-factory/test --set local_method=cmaes
"""
import numpy as np
from calib.space import Space, Variable


class PILoop:
    def __init__(self):
        self.theta_space = Space((Variable("a", 0.80, 0.98), Variable("b", 0.02, 0.2)))
        self.x_space = Space((Variable("Kp", 0.0, 10.0), Variable("Ki", 0.0, 2.0)))

    def sample_theta(self, n, seed):
        lo, hi = self.theta_space.lower, self.theta_space.upper
        return lo + np.random.default_rng(seed).random((n, 2)) * (hi - lo)

    def evaluate(self, x, theta, seed=0):
        kp, ki = float(x[0]), float(x[1])
        a, b = float(theta[0]), float(theta[1])
        y = e_int = 0.0
        err = eff = 0.0
        for k in range(300):
            e = 1.0 - y
            e_int += e
            u = kp * e + ki * e_int
            y = a * y + b * u
            if abs(y) > 1e3:
                return 1e3
            err += abs(e)
            eff += u * u
        return err / 300 + 1e-3 * eff / 300


def make():
    return PILoop()
