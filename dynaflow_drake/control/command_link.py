"""The command-link core: which action the plant applies at control tick k, for B trials (numpy or jax.numpy, `xp`).

The action sent at tick k arrives at its precomputed arrival tick (-1: never; disturbances.latency draws them).
Each tick applies the newest action arriving on it, else keeps the last one applied (0 before any). The state is
(sent (B, n, A): slot k % n holds the action sent at tick k, arrival (B, n), applied (B, A)); n bounds how many
sends may still be in flight (the largest delay + 1). Both executors call it: the Drake CommandLinkSystem with
B = 1, the batched executor inside its scan.
"""

from __future__ import annotations

import numpy as np


def link_state(batch: int, slots: int, action_dim: int, dtype=np.float64, xp=np):
    """The link before any send: nothing in flight, the zero action applied."""
    return (xp.zeros((batch, slots, action_dim), dtype), xp.full((batch, slots), -1, xp.int32 if xp is not np else np.int64),
            xp.zeros((batch, action_dim), dtype))


def link_step(state, k, u, arrival, xp=np):
    """Send u (B, A) at tick k, arriving at arrival (B,); returns (state, the actions (B, A) applied over tick k)."""
    sent, when, applied = state
    n = sent.shape[1]
    slots = xp.arange(n)
    mine = slots == k % n
    sent = xp.where(mine[None, :, None], xp.asarray(u, sent.dtype)[:, None, :], sent)
    when = xp.where(mine[None, :], xp.asarray(arrival, when.dtype)[:, None], when)
    send_tick = k - (k - slots) % n
    hit = when == k
    newest = xp.argmax(xp.where(hit, send_tick, -1), axis=1)
    chosen = xp.take_along_axis(sent, newest[:, None, None], axis=1)[:, 0]
    applied = xp.where(hit.any(axis=1)[:, None], chosen, applied)
    return (sent, when, applied), applied
