"""DDAT's state-only projection onto a polytope approximating the one-step reachable set, step by step along a plan.

For a transition from the (already projected) state s_t to the generated s_{t+1}: the K vertex actions
a_k are simulated from s_t with Φ's one-step f, giving reachable states r_k = f(s_t, a_k); the simplex
weights λ (λ >= 0, Σλ = 1) minimizing |Σ λ_k v(r_k) - v(s_{t+1})| over the 18 velocity dims (DDAT
projects velocities) are found, and the projected state is Σ λ_k r_k: a point of the polytope conv{r_k}
in all 37 dims. (DDAT rebuilds the positions from the projected velocities by one semi-implicit Euler
step of the control period; Φ integrates `substeps` physics steps per action, where the next positions
also depend on the velocities in between, so the positions here come from the same convex combination.)
It runs t = 0 .. H-1 from x0, each projection starting from the previous projected state.

Vertex actions (the paper: 512 extremum and 512 random points instead of DDAT's 2^12 = 4,096 box
corners): `extremum` distinct corners of the action box [-1, 1]^12 drawn uniformly without replacement
from the 4,096, and `random` actions uniform in the box, both from numpy seed `seed`; the same K
actions serve every transition, as DDAT's corners do.

The simplex-constrained least squares is solved exactly enough by non-negative least squares with the
constraint Σλ = 1 appended as a heavily weighted row (scipy.optimize.nnls), then λ / Σλ.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S

EXTREMUM, RANDOM, SEED = 512, 512, 0
MATCHED = slice(S.NQ, S.STATE_DIM)  # the velocity dims DDAT projects
SUM_WEIGHT = 1e4  # weight of the Σλ = 1 row, relative to the scale of the matched values


def vertex_actions(extremum: int = EXTREMUM, random: int = RANDOM, seed: int = SEED) -> np.ndarray:
    """(extremum + random, 12): distinct corners of [-1, 1]^12, then uniform random actions in the box."""
    corners = 2 ** S.ACTION_DIM
    if not 0 <= extremum <= corners or random < 0 or extremum + random < 1:
        raise UserInputError(f"projection: expected 0 <= extremum <= {corners}, random >= 0 and at least one vertex, "
                             f"got extremum={extremum}, random={random}")
    rng = np.random.default_rng(seed)
    idx = rng.choice(corners, extremum, replace=False)
    signs = 2.0 * ((idx[:, None] >> np.arange(S.ACTION_DIM)) & 1) - 1.0
    return np.concatenate([signs, rng.uniform(-1.0, 1.0, (random, S.ACTION_DIM))])


def simplex_least_squares(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """λ (K,) on the simplex minimizing |A.T λ - b| for vertices A (K, d) and a target b (d,)."""
    w = SUM_WEIGHT * max(1.0, float(np.abs(A).max()), float(np.abs(b).max()))
    lam, _ = nnls(np.vstack([A.T, np.full((1, A.shape[0]), w)]), np.append(b, w), maxiter=50 * A.shape[0])
    return lam / lam.sum()


def project_transition(step, x: np.ndarray, x_next: np.ndarray, vertices: np.ndarray):
    """Project x_next (B, 37) onto the polytope of states reachable from x (B, 37): (projected (B, 37), λ (B, K), reachable (B, K, 37))."""
    B, K = x.shape[0], vertices.shape[0]
    reach = step(np.repeat(x, K, axis=0), np.tile(vertices, (B, 1))).reshape(B, K, S.STATE_DIM)
    lam = np.stack([simplex_least_squares(reach[b][:, MATCHED], x_next[b, MATCHED]) for b in range(B)])
    return np.einsum("bk,bkd->bd", lam, reach), lam, reach


def project_plan(step, x0: np.ndarray, plan: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Plans (B, H, 37) from x0 (B, 37) projected transition by transition (each from the previous projected state)."""
    x, out = np.asarray(x0, np.float64), np.empty(np.shape(plan))
    for i in range(out.shape[1]):
        x = out[:, i] = project_transition(step, x, np.asarray(plan[:, i], np.float64), vertices)[0]
    return out
