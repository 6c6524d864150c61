"""The evaluated methods, selectable by name, all behind one interface: sample(x0, c, key) -> (states, actions or None).

kind        checkpoint  states (B, H, 37)                                         actions (B, H, 12)
dynaflow    dynaflow    Φ(x0, its actions)                                        its actions
vanilla     vanilla     its predicted states                                      -
sa-state    sa          its predicted states                                      its action channels
sa-rollout  sa          Φ(x0, its actions)                                        its actions
guidance    vanilla     Vanilla sampling steered by ∇ of the ID-based SAE         -
projection  vanilla     Vanilla states projected step by step (DDAT, state-only)  -
tracker     vanilla     Vanilla plan executed by the ID model in Φ's f            the ID model's

x0 (B, 37) and c (B, 39) are raw; `key` (an int) seeds the initial Gaussian sample, drawn as the
planner draws it, so one key gives every method the same noise. guidance and tracker need the
inverse-dynamics model (`dynaflow train-id`). Options per kind: KINDS[kind].options.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from dynaflow_drake.baselines.projection import EXTREMUM, RANDOM, SEED, project_plan, vertex_actions
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout

# physics.backend.use_mujoco_c's rule, in words for results.json
PHI_RULE = "DynaFlow states and SA-Rollout: Φ in MuJoCo C (float64) on a CPU, MJX (float32) on an accelerator, as the planner"
GUIDANCE_SCALE, GUIDANCE_STEPS = 3e-5, 30  # docs/evaluation.md: the sweep they were chosen from


@dataclasses.dataclass(frozen=True)
class Kind:
    checkpoint_method: str
    options: dict  # name -> default
    needs_id: bool = False


KINDS = {
    "dynaflow": Kind("dynaflow", {}),
    "vanilla": Kind("vanilla", {}),
    "sa-state": Kind("sa", {}),
    "sa-rollout": Kind("sa", {}),
    "guidance": Kind("vanilla", {"scale": GUIDANCE_SCALE, "steps": GUIDANCE_STEPS}, needs_id=True),
    "projection": Kind("vanilla", {"extremum": EXTREMUM, "random": RANDOM, "seed": SEED}),
    "tracker": Kind("vanilla", {}, needs_id=True),
}
SA_LABELS = {"sa-state": "State", "sa-rollout": "Rollout"}


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One entry: a method kind on a checkpoint; `source` names the checkpoint in the report."""

    kind: str
    checkpoint: Path
    source: str
    options: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise UserInputError(f"method kind: expected one of {list(KINDS)}, got {self.kind!r}")
        unknown = sorted(set(self.options) - set(KINDS[self.kind].options))
        if unknown:
            raise UserInputError(f"method {self.kind}: unknown option(s) {unknown}; expected some of {sorted(KINDS[self.kind].options)}")

    def option(self, name: str):
        return self.options.get(name, KINDS[self.kind].options[name])


def parse_method(spec: str) -> tuple[str, MethodSpec]:
    """'NAME=KIND:CHECKPOINT[,key=value...]' -> (NAME, MethodSpec), with one-line errors."""
    name, sep, rest = spec.partition("=")
    kind, sep2, rest = rest.partition(":")
    parts = rest.split(",")
    if not sep or not sep2 or not name.strip() or not parts[0].strip():
        raise UserInputError(f"--method: expected NAME=KIND:CHECKPOINT[,key=value...], got {spec!r}")
    options = {}
    for item in parts[1:]:
        key, eq, value = item.partition("=")
        if not eq:
            raise UserInputError(f"--method {name}: expected key=value after the checkpoint, got {item!r}")
        try:
            options[key.strip()] = float(value) if key.strip() == "scale" else int(value)
        except ValueError:
            raise UserInputError(f"--method {name}: {key.strip()}: expected a number, got {value!r}") from None
    name = name.strip()
    return name, MethodSpec(kind.strip(), Path(parts[0].strip()), name, options)


def methods_from_checkpoints(checkpoints: dict[str, Path]) -> dict[str, MethodSpec]:
    """The entries of `--checkpoint NAME=PATH`: the checkpoint's own method; an 'sa' one gives NAME-State and NAME-Rollout."""
    from dynaflow_drake.flow.checkpoint import read_manifest  # flax: not at CLI startup (the CLI imports this module)

    out = {}
    for name, path in checkpoints.items():
        method = read_manifest(path)["train_config"]["method"]
        if method == "sa":
            out.update({f"{name}-{SA_LABELS[k]}": MethodSpec(k, path, name) for k in SA_LABELS})
        else:
            out[name] = MethodSpec(method, path, name)
    return out


def check_checkpoint_method(spec: MethodSpec, label: str, method: str) -> None:
    """Refuse a kind on a checkpoint of another method (e.g. guidance on a DynaFlow checkpoint)."""
    want = KINDS[spec.kind].checkpoint_method
    if method != want:
        raise UserInputError(f"{label}: method {spec.kind} needs a '{want}' checkpoint, {spec.checkpoint} is a '{method}' one")


def phi(cfg):
    """Φ(x0 (B,37), U (B,H,12)) -> (B,H,37) numpy as the planner rolls DynaFlow out: MuJoCo C or MJX (use_mujoco_c)."""
    from dynaflow_drake.physics.backend import use_mujoco_c  # JAX: not at CLI startup (the CLI imports this module)
    from dynaflow_drake.physics.mjx_rollout import jitted_rollout  # JAX: not at CLI startup (the CLI imports this module)

    if use_mujoco_c():
        sim = MujocoRollout(cfg)
        return lambda x0, U: sim.rollout(np.asarray(x0, np.float64), np.asarray(U, np.float64))
    rollout = jitted_rollout(cfg, "float32", True)
    return lambda x0, U: np.asarray(rollout(np.asarray(x0, np.float32), np.asarray(U, np.float32)))


class Context:
    """What samplers share: the batch size, flow steps, the inverse-dynamics model, one planner (and one guided sampler) per checkpoint."""

    def __init__(self, batch: int, flow_steps: int = 1, id_model: Path | None = None):
        self.batch, self.flow_steps, self.id_model_path = batch, flow_steps, id_model
        self._planners, self._id = {}, None

    def planner(self, path: Path):
        from dynaflow_drake.flow.planner import load_planner  # JAX: not at CLI startup (the CLI imports this module)

        key = str(Path(path).resolve())
        if key not in self._planners:
            self._planners[key] = load_planner(path, flow_steps=self.flow_steps, batch=self.batch)
        return self._planners[key]

    def guidance(self, path: Path, id_model):
        """The guided sampler of a Vanilla checkpoint (the scale is an argument: one compile per `steps` serves a sweep)."""
        key = ("guidance", str(Path(path).resolve()))
        if key not in self._planners:
            self._planners[key] = _compile_guidance(self.planner(path), path, id_model, self.flow_steps)
        return self._planners[key]

    def inverse_dynamics(self, label: str, cfg):
        from dynaflow_drake.baselines.inverse_dynamics import check_same_robot, load_inverse_dynamics  # flax: not at CLI startup (the CLI imports this module)

        if self.id_model_path is None:
            raise UserInputError(f"{label}: this method needs the inverse-dynamics model: pass --id-model (made by `dynaflow train-id`)")
        if self._id is None:
            self._id = load_inverse_dynamics(self.id_model_path)
        check_same_robot(self._id, cfg, f"{label} (--id-model {self.id_model_path})")
        return self._id


class Sampler:
    """One method on one checkpoint: `sample(x0, c, key)`, `cfg` (the robot), `describe()` (for results.json)."""

    def __init__(self, label: str, spec: MethodSpec, ctx: Context):
        self.label, self.spec, self.ctx = label, spec, ctx
        self.planner = ctx.planner(spec.checkpoint)
        check_checkpoint_method(spec, label, self.planner.method)
        self.cfg = self.planner.cfg
        self.id_model = ctx.inverse_dynamics(label, self.cfg) if KINDS[spec.kind].needs_id else None
        self.options = {k: spec.option(k) for k in KINDS[spec.kind].options}
        self._setup()

    def _setup(self) -> None:
        """Per-kind preparation (compiles what sampling needs)."""
        kind = self.spec.kind
        if kind == "sa-rollout":
            self._phi = phi(self.cfg)
        elif kind in ("projection", "tracker"):
            from dynaflow_drake.baselines.stepper import OneStep  # JAX: not at CLI startup (the CLI imports this module)

            self._step = OneStep(self.cfg)
            if kind == "projection":
                self._vertices = vertex_actions(self.options["extremum"], self.options["random"], self.options["seed"])
        elif kind == "guidance":
            if not (np.isfinite(self.options["scale"]) and self.options["scale"] >= 0 and self.options["steps"] >= 1):
                raise UserInputError(f"{self.label}: guidance expects scale >= 0 and steps >= 1, got {self.options}")
            self._guided = self.ctx.guidance(self.spec.checkpoint, self.id_model)

    def sample(self, x0: np.ndarray, c: np.ndarray, key: int):
        """x0 (B, 37), c (B, 39) raw, key an int -> (states (B, H, 37), actions (B, H, 12) or None)."""
        kind = self.spec.kind
        if kind == "guidance":
            return self._guided(x0, c, key, self.options["scale"], self.options["steps"]), None
        states, actions = self.planner.plan_batch(x0, c, key)
        if kind == "sa-rollout":
            return self._phi(x0, actions), actions
        if kind == "projection":
            return project_plan(self._step, x0, states, self._vertices), None
        if kind == "tracker":
            from dynaflow_drake.baselines.tracker import track_plan  # JAX: not at CLI startup (the CLI imports this module)

            return track_plan(self._step, self.id_model, x0, states)
        return states, actions

    def variant(self) -> str:
        return {"dynaflow": "Φ(x0, predicted actions)", "vanilla": "predicted states", "sa-state": "predicted states",
                "sa-rollout": "Φ(x0, predicted actions)", "guidance": "Vanilla sampling with SAE guidance",
                "projection": "Vanilla states projected onto the reachable-set polytope",
                "tracker": "Vanilla plan tracked by the inverse-dynamics model in f"}[self.spec.kind]

    def describe(self) -> dict:
        out = {"kind": self.spec.kind, "checkpoint": self.spec.source, "options": self.options}
        if self.id_model is not None:
            out["id_model"] = {"path": str(self.ctx.id_model_path), "held_out": self.id_model.meta.get("held_out"),
                               "dataset_hash": self.id_model.meta.get("dataset_hash")}
        if self.spec.kind == "projection":
            out["vertices"] = (f"{self.options['extremum']} distinct corners of [-1, 1]^12 (uniform without replacement) + "
                               f"{self.options['random']} uniform random actions, numpy seed {self.options['seed']}")
        return out


def _compile_guidance(planner, checkpoint: Path, id_model, flow_steps: int):
    """(x0, c, key, scale, steps) -> guided states, numpy, with the planner's base x/y shift and initial noise."""
    import jax  # JAX: not at CLI startup (the CLI imports this module)
    import jax.numpy as jnp  # JAX: not at CLI startup (the CLI imports this module)

    from dynaflow_drake.baselines.guidance import guided_sample  # JAX: not at CLI startup (the CLI imports this module)
    from dynaflow_drake.batching import one_blas_thread  # JAX: not at CLI startup (the CLI imports this module)
    from dynaflow_drake.flow.checkpoint import load_checkpoint  # flax: not at CLI startup (the CLI imports this module)
    from dynaflow_drake.flow.sampler import initial_noise  # JAX: not at CLI startup (the CLI imports this module)

    model, params = planner.model, jax.device_put(load_checkpoint(checkpoint).ema_params)

    @functools.partial(jax.jit, static_argnums=6)
    def run(params, id_params, x0, c, z0, scale, steps):  # weights as arguments, not compile-time constants
        return guided_sample(model, params, dataclasses.replace(id_model, params=id_params), x0, c, z0, scale, flow_steps, steps)

    def sample(x0, c, key, scale, steps=GUIDANCE_STEPS):
        x0 = np.asarray(x0, np.float32)
        shift = np.zeros_like(x0)
        shift[:, :2] = x0[:, :2]
        z0 = initial_noise(model, jax.random.PRNGKey(key), x0.shape[0])
        with one_blas_thread():  # the SAE solver's guard against OpenBLAS threads on shared cores
            states = np.asarray(run(params, id_model.params, jnp.asarray(x0 - shift), jnp.asarray(c, jnp.float32), z0,
                                    jnp.float32(scale), int(steps)))
        return states + shift[:, None, :]

    return sample
