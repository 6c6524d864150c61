"""Expert evaluation: the metric functions on synthetic data and a short end-to-end run of a known expert."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.cli import main
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert.evaluate import (
    EvalConfig, binned_rmse, contact_pattern_score, eval_commands, evaluate, format_report,
)

T = 40


def _sequence(offsets, period=10, duty=0.5):
    """Contacts (T, 4) of an ideal clocked gait with per-leg phase offsets (legs FR, FL, RR, RL)."""
    phase = (np.arange(T)[:, None] / period + np.asarray(offsets)[None]) % 1.0
    return phase < duty


def test_perfect_trot_and_bound_score_one_for_their_gait_only():
    trot = _sequence((0.0, 0.5, 0.5, 0.0))
    bound = _sequence((0.0, 0.0, 0.5, 0.5))
    assert contact_pattern_score(trot, "trot") == 1.0
    assert contact_pattern_score(trot, "bound") == 0.0
    assert contact_pattern_score(bound, "bound") == 1.0
    assert contact_pattern_score(bound, "trot") == 0.0


def test_standing_pronking_and_masking_score_as_defined():
    stand = np.ones((T, 4), bool)
    assert contact_pattern_score(stand, "trot") == 0.0  # the pairs never differ
    pronk = _sequence((0.0, 0.0, 0.0, 0.0))
    assert contact_pattern_score(pronk, "bound") == 0.0
    trot = _sequence((0.0, 0.5, 0.5, 0.0))
    trot[:10] = True  # a 10-step standing transient, masked out
    mask = np.arange(T) >= 10
    assert contact_pattern_score(trot, "trot") == pytest.approx(0.75)
    assert contact_pattern_score(trot, "trot", mask) == 1.0
    late = trot.copy()
    late[mask & (np.arange(T) % 10 == 0), 0] = ~late[mask & (np.arange(T) % 10 == 0), 0]  # FR one step off per cycle
    assert contact_pattern_score(late, "trot", mask) == pytest.approx(0.9)


def test_binned_rmse_per_speed_bin():
    cmd = np.array([0.2, 0.4, 0.7, 1.2, 1.9, 2.0, -0.5])
    measured = cmd[:, None] + np.array([0.1, -0.1, 0.3, 0.0, 0.2, 0.2, 5.0])[:, None] * np.ones((1, 6))
    mask = np.ones(measured.shape, bool)
    rows = binned_rmse(cmd, measured, mask, (0.0, 0.5, 1.0, 1.5, 2.0))
    assert [r["episodes"] for r in rows] == [2, 1, 1, 2]  # 2.0 belongs to the last bin; -0.5 to none
    np.testing.assert_allclose([r["rmse"] for r in rows], [0.1, 0.3, 0.0, 0.2], atol=1e-9)
    np.testing.assert_allclose(rows[0]["mean_error"], 0.0, atol=1e-9)


def test_eval_commands_are_stratified_and_seeded():
    ec = EvalConfig()
    a = eval_commands(ec, 30, jax.random.PRNGKey(0))
    b = eval_commands(ec, 30, jax.random.PRNGKey(0))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (30, 3)
    strata = np.floor((a[:, 0] - ec.command_low[0]) / (ec.command_high[0] - ec.command_low[0]) * 30)
    assert sorted(strata.astype(int).tolist()) == list(range(30))
    assert np.all(a >= np.asarray(ec.command_low)) and np.all(a <= np.asarray(ec.command_high))


class HoldExpert:
    """Holds the nominal pose (u = 0): never falls, never steps, never moves."""

    name = "hold"
    gaits = ("trot", "bound")
    command_range = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def init_carry(self, key, batch):
        return {"t": jnp.zeros((batch,))}

    def act(self, carry, x, command, gait):
        return {"t": carry["t"] + 1}, jnp.zeros((x.shape[0], 12), x.dtype)


@pytest.mark.slow
def test_evaluate_a_standing_expert(cfg):
    ec = EvalConfig(episodes_per_gait=8, seconds=1.0, transient_s=0.2)
    report = evaluate(HoldExpert(), cfg, ec, log=lambda s: None)
    assert report["fall_rate"] == 0.0
    for g in ("trot", "bound"):
        r = report["gaits"][g]
        assert r["contact_score"] == 0.0  # all four feet stay down
        # It does not move, so the error is the commanded speed: RMSE of the last bin is within [1.5, 2].
        last = r["vx_bins"][-1]
        assert last["episodes"] >= 1 and 1.4 < last["rmse"] < 2.05 and last["mean_error"] < -1.4
    names = [t["name"] for t in report["targets"]]
    assert names[0] == "fall rate" and report["targets"][0]["pass"] and not report["pass"]
    text = format_report(report)
    assert text.splitlines()[-1] == "overall: FAIL" and "contact-pattern score" in text


def test_eval_config_and_cli_reject_bad_input(tmp_path, capsys):
    with pytest.raises(UserInputError, match="--episodes"):
        EvalConfig(episodes_per_gait=0)
    assert main(["expert", "eval", "--expert", str(tmp_path / "none.npz")]) == 2
    assert "not found" in capsys.readouterr().err


@pytest.mark.slow
def test_shipped_policy_walks_both_gaits(cfg):
    """The policy under models/expert/ still loads on the current conventions and trots and bounds on Φ."""
    from dynaflow_drake.commands.expert import SHIPPED_POLICY
    from dynaflow_drake.expert.policy import load_expert

    if not SHIPPED_POLICY.exists():
        pytest.skip("no shipped policy")
    ec = EvalConfig(episodes_per_gait=6, seconds=2.0, transient_s=1.0, seed=1)
    report = evaluate(load_expert(SHIPPED_POLICY, cfg), cfg, ec, log=lambda s: None)
    assert report["fall_rate"] == 0.0
    for g in ("trot", "bound"):
        r = report["gaits"][g]
        assert r["contact_score"] > ec.target_contact_score, g
        assert max(b["rmse"] for b in r["vx_bins"]) < ec.target_vx_rmse, g
