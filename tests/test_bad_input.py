"""Bad input never gives a traceback: each file of the corpus (scenario, Monte Carlo spec, training config) makes
`dynaflow` exit 2 with one line on stderr, writing and starting nothing; a seeded fuzz of every shipped scenario
through `dynaflow run`'s checks ends in acceptance or one UserInputError line, never another exception."""

import random
import shutil
import time

import pytest

from dynaflow_drake import cli, yaml_input
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import REPO_ROOT
from dynaflow_drake.composition.runnable import load_runnable

SCENARIOS = sorted((REPO_ROOT / "scenarios").glob("*.yaml"))
PUSH_RECOVERY = REPO_ROOT / "scenarios" / "push_recovery.yaml"
DEPTH = yaml_input.MAX_DEPTH


def _nested_lists(n: int) -> bytes:
    return b"description: " + b"[" * n + b"]" * n + b"\n"


def _nested_mappings(n: int) -> bytes:
    return b"".join(b"  " * i + b"a:\n" for i in range(n)) + b"  " * n + b"a: 1\n"


def _alias_bomb() -> bytes:  # "billion laughs": 10**9 values from 10 lines
    lines = [b"_l0: &l0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [b"_l%d: &l%d [%s]" % (i, i, b", ".join([b"*l%d" % (i - 1)] * 10)) for i in range(1, 10)]
    return b"\n".join(lines) + b"\n"


# The same pathological files for every kind of input: (content, expected part of the one line).
PATHOLOGICAL = {
    "non_utf8": (b"seed: 1\n\xff\xfe\x00garbage\n", "not UTF-8 text (byte 0xff at offset 8)"),
    "latin1": ("description: caf\u00e9\n".encode("latin-1"), "not UTF-8 text"),
    "200k_brackets": (b"[" * 200_000, "nest"),  # libyaml's own depth limit or ours, whichever comes first
    "nested_lists": (_nested_lists(DEPTH + 1), f"line 1: nested deeper than {DEPTH} levels"),
    "nested_mappings": (_nested_mappings(DEPTH + 5), f"line {DEPTH + 1}: nested deeper than {DEPTH} levels"),
    "alias_bomb": (_alias_bomb(), "values once aliases are expanded"),
    "recursive_alias": (b"_a: &a [*a]\n", "alias *a comes before its anchor's value is complete"),
    "over_1mib": (b"# " + b"x" * yaml_input.MAX_BYTES + b"\n", "larger than the 1 MiB limit"),
    "nul_byte": (b"seed: 1\n\x00\n", "line 2: character #x0000 is not allowed in YAML"),
    "syntax": (b"seed: [1,\n", "invalid YAML at line 2"),
}
# Per kind: (command line for a file path and an out folder, specific bad files).
KINDS = {
    "scenario": (lambda p, out: ["run", str(p), "--out", str(out), "--no-progress"], {
        "duplicate_key": (b"duration: 6.0\nrobot: !MujocoGo1 {}\nduration: 2.0\n", "line 3: duplicate key 'duration'"),
        "duplicate_nested_key": (b"controller: !DynaFlow {actions_per_plan: 5, actions_per_plan: 1}\n",
                                 "line 1: duplicate key 'actions_per_plan'"),
        "wrong_type": (b"duration: fast\n", "duration: expected float, got 'fast'"),
        "wrong_nested_type": (b"controller: !DynaFlow {latency_ticks: [1]}\n", "controller.latency_ticks: expected int"),
        "unknown_key": (b"durration: 6.0\n", "durration: unknown key"),
        "boolean_key": (b"on: 1\n", "True: expected a field name"),
    }),
    "montecarlo_spec": (lambda p, out: ["montecarlo", str(PUSH_RECOVERY), "--spec", str(p), "--out", str(out), "--no-progress"], {
        "duplicate_key": (b"trials: 10\nseed: 0\ntrials: 20\n", "line 3: duplicate key 'trials'"),
        "duplicate_nested_key": (b"push:\n  magnitude: [0, 1]\n  magnitude: [0, 2]\n", "line 3: duplicate key 'magnitude'"),
        "wrong_type": (b"trials: many\n", "trials: expected an integer >= 1, got 'many'"),
        "wrong_nested_type": (b"grid: {flow_steps: one}\n", "grid.flow_steps: expected a non-empty list"),
        "unknown_key": (b"trails: 10\n", "trails: unknown key"),
        "tag": (b"trials: !!python/object/apply:os.system [touch pwned]\n", "invalid YAML"),
    }),
    "train_config": (lambda p, out: ["train", "--dataset", str(p.parent / "absent.npz"), "--config", str(p), "--out", str(out)], {
        "duplicate_key": (b"steps: 10\nbatch_size: 8\nsteps: 20\n", "line 3: duplicate key 'steps'"),
        "duplicate_nested_key": (b"model: {depth: 2, depth: 3}\n", "line 1: duplicate key 'depth'"),
        "wrong_type": (b"learning_rate: fast\n", "learning_rate: expected a number, got 'fast'"),
        "yaml11_float": (b"learning_rate: 2e-4\n", "learning_rate: expected a number (YAML reads 2e-4 as text"),
        "wrong_nested_type": (b"state_weights: {joint_position: heavy}\n", "state_weights.joint_position: expected a number"),
        "unhashable_preset": (b"preset: [small]\n", "preset: expected str, got a list"),
        "unknown_key": (b"stepz: 10\n", "unknown keys ['stepz']"),
    }),
}
CASES = [(kind, name) for kind, (_, own) in KINDS.items() for name in [*PATHOLOGICAL, *own]]


@pytest.fixture
def nothing_starts(monkeypatch):
    """Fail the test if a run gets as far as a viewer, a diagram or Monte Carlo trials."""
    from dynaflow_drake.composition import station
    from dynaflow_drake.montecarlo import run
    from dynaflow_drake.systems import visualization

    def started(*args, **kwargs):
        raise AssertionError("bad input got past the checks")

    for module, name in ((visualization, "make_meshcat"), (station, "build_diagram"), (run, "run_trials"),
                         (run, "_run_cells")):
        monkeypatch.setattr(module, name, started)


def _one_line_error(argv, capsys) -> str:
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dynaflow: error: "), captured.err
    assert "Traceback" not in captured.err + captured.out
    return lines[0]


@pytest.mark.parametrize("kind, name", CASES)
def test_bad_file_exits_2_with_one_line_naming_it_and_writes_nothing(tmp_path, capsys, nothing_starts, kind, name):
    argv_of, own = KINDS[kind]
    content, expected = {**PATHOLOGICAL, **own}[name]
    path = tmp_path / f"{name}.yaml"
    path.write_bytes(content)
    out = tmp_path / "out"
    line = _one_line_error(argv_of(path, out), capsys)
    assert line.startswith(f"dynaflow: error: {path}: ") and expected in line, line
    assert not out.exists() and not (tmp_path / "pwned").exists()


def test_a_10_mb_file_is_refused_without_parsing_it(tmp_path, capsys):
    path = tmp_path / "big.yaml"
    path.write_bytes(b"commands:\n" + b"- {start_time: 0.0, gait: trot, velocity: [1.0, 0.0, 0.0]}\n" * 175_000)
    t0 = time.perf_counter()
    line = _one_line_error(["run", str(path), "--out", str(tmp_path / "out")], capsys)
    assert "larger than the 1 MiB limit" in line and time.perf_counter() - t0 < 5.0  # was 76 s, parsing all of it


@pytest.mark.parametrize("flag, value, expected", [
    ("--scenario-text", "{duration: 1, duration: 2}", "--scenario-text: line 1: duplicate key 'duration'"),
    ("--scenario-text", "{description: " + "[" * 200_000 + "}", "--scenario-text: "),
    ("--scenario-text", "{duration: \udcff}", "--scenario-text: not UTF-8 text"),  # undecodable argv bytes
    ("--set", "duration=fast", "--set duration=fast: duration: expected float"),
    ("--set", "duration=[[[[", "--set duration=[[[[: invalid YAML"),
])
def test_bad_overrides_exit_2_with_one_line(tmp_path, capsys, nothing_starts, flag, value, expected):
    out = tmp_path / "out"
    line = _one_line_error(["run", str(REPO_ROOT / "scenarios" / "stand.yaml"), "--out", str(out), flag, value], capsys)
    assert expected in line, line
    assert not out.exists()


@pytest.mark.parametrize("checkpoint, expected", [
    ("nope", f"controller.planner.checkpoint: checkpoint folder not found: nope (looked for {REPO_ROOT / 'nope'})"),
    ("models", f"controller.planner.checkpoint: {REPO_ROOT / 'models'}: not a checkpoint (no checkpoint.json)"),
])
def test_a_bad_checkpoint_is_refused_before_any_viewer_starts(tmp_path, capsys, monkeypatch, nothing_starts,
                                                               checkpoint, expected):
    monkeypatch.chdir(REPO_ROOT)  # the current directory is the repo root: the path is named once
    out = tmp_path / "out"
    line = _one_line_error(["run", "scenarios/trot_closed_loop.yaml", "--meshcat", "--out", str(out),
                            "--set", f"controller.planner.checkpoint={checkpoint}"], capsys)
    assert line == f"dynaflow: error: scenarios/trot_closed_loop.yaml: {expected}"
    assert not out.exists()


def test_the_reader_accepts_what_is_fine(tmp_path):
    for path in [*SCENARIOS, REPO_ROOT / "scenarios" / "montecarlo" / "push_recovery.yaml"]:
        yaml_input.check_text(yaml_input.read_text(path, "file"), str(path))
    assert yaml_input.load(_nested_lists(DEPTH - 1).decode(), "deep")["description"]  # depth DEPTH: the root + DEPTH - 1
    assert yaml_input.load(_nested_mappings(DEPTH - 1).decode(), "deep")["a"]
    merged = yaml_input.load("_b: &b {x: 1}\n_c: &c {y: 2}\nm:\n  <<: [*b, *c]\n  z: 3\nn: [*b, *b]\n", "merge")
    assert merged["m"] == {"x": 1, "y": 2, "z": 3} and merged["n"] == [{"x": 1}, {"x": 1}]
    with pytest.raises(UserInputError, match="line 4: duplicate key '<<'"):  # yaml would keep only the last merge
        yaml_input.load("_b: &b {x: 1}\nm:\n  <<: *b\n  <<: *b\n", "merge")
    exact = tmp_path / "exact.yaml"
    exact.write_bytes(b"# " + b"x" * (yaml_input.MAX_BYTES - 3) + b"\n")
    assert yaml_input.load(yaml_input.read_text(exact, "file"), str(exact)) is None


def test_a_good_training_config_still_loads(tmp_path):
    from dynaflow_drake.flow.config import TrainConfig

    path = tmp_path / "c.yaml"
    path.write_text("preset: small\nsteps: 10\nlearning_rate: 2.0e-4\nmodel: {depth: 2}\n"
                    "state_weights: {joint_position: 2}\ntime_weights: [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 2]\n")
    c = TrainConfig.load(str(path))
    assert (c.steps, c.batch_size, c.learning_rate, c.model.depth, c.state_weights["joint_position"]) == (10, 64, 2e-4, 2, 2)


# ----------------------------------------------------------------------------------------------- fuzz

FUZZ_PER_SCENARIO = 250  # x 9 shipped scenarios: 2,250 cases
TOKENS = [b"[", b"]", b"{", b"}", b":", b": ", b"!", b"!Push", b"&a ", b"*a", b"\t", b"\x00", b"\xff", b"\xc3", b"- ", b"#",
          b"'", b'"', b"\n", b"  ", b"-1", b"nan", b"1e400", b"~", b"<<: ", b"? ", b"%", b"|", b",", b"\\"]
VALUES = [b"nan", b"-.inf", b"-1", b"0", b"1e308", b"123456789012345678901234567890", b"~", b"[]", b"{}", b"''",
          b"!Push {}", b"!HoldPose {}", b"!Foo {}", b"[1, 2]", b"{a: 1}", b"*a", b"&a [1]", b"true", b"0x10", b"2e-4",
          b"trot", b"!!str 5", b"!!binary aGk=", b"[" * 50]


def _mutate(data: bytes, rng: random.Random) -> bytes:
    """1 to 3 random edits: a byte changed, a token inserted, bytes deleted; a line duplicated, deleted, indented,
    given another value, or swapped with another line."""
    for _ in range(rng.randint(1, 3)):
        i, lines = rng.randrange(len(data) + 1), data.split(b"\n")
        li, lj = rng.randrange(len(lines)), rng.randrange(len(lines))
        swapped = list(lines)
        swapped[li], swapped[lj] = lines[lj], lines[li]
        edits = [
            lambda: data[:i] + bytes([rng.randrange(256)]) + data[i + 1:],
            lambda: data[:i] + rng.choice(TOKENS) + data[i:],
            lambda: data[:i] + data[i + rng.randint(1, 20):],
            lambda: lines[:li + 1] + lines[li:],
            lambda: lines[:li] + lines[li + 1:],
            lambda: lines[:li] + [rng.choice([b"  ", b"\t", b"- "]) + lines[li]] + lines[li + 1:],
            lambda: lines[:li] + [lines[li].partition(b":")[0] + b": " + rng.choice(VALUES)] + lines[li + 1:],
            lambda: swapped,
        ]
        data = rng.choice(edits)()
        data = data if isinstance(data, bytes) else b"\n".join(data)
    return data


def test_fuzzed_scenarios_are_accepted_or_refused_in_one_line(tmp_path):
    rng = random.Random(20240)
    outcomes = {"accepted": 0, "refused": 0}
    t0 = time.perf_counter()
    for scenario in SCENARIOS:
        original = scenario.read_bytes()
        for k in range(FUZZ_PER_SCENARIO):
            path = tmp_path / f"{scenario.stem}_{k}.yaml"
            path.write_bytes(_mutate(original, rng))
            try:
                load_runnable(path)  # what `dynaflow run` checks before it builds or starts anything
                outcomes["accepted"] += 1
            except UserInputError as e:
                assert "\n" not in str(e) and str(e).startswith(f"{path}: "), (path.read_bytes(), str(e))
                outcomes["refused"] += 1
            except Exception as e:  # RecursionError, AttributeError, ...: a traceback for the user
                raise AssertionError(f"{path}: {type(e).__name__}: {e}\n{path.read_bytes()!r}") from e
    total = sum(outcomes.values())
    print(f"fuzz: {total} cases, {outcomes}, {time.perf_counter() - t0:.1f} s")
    assert total == FUZZ_PER_SCENARIO * len(SCENARIOS) >= 1000
    assert outcomes["accepted"] > 0.05 * total and outcomes["refused"] > 0.5 * total  # the mutations do both


# ------------------------------------------------------------------------------------- preflight

PUSH_RECOVERY_SPEC = REPO_ROOT / "scenarios" / "montecarlo" / "push_recovery.yaml"
HOLD = REPO_ROOT / "tests" / "data" / "hold_under_pushes.yaml"


def _corrupt_copy(src, dst):
    """A copy of a checkpoint with one byte of its weights flipped (the manifest still names the old hash)."""
    shutil.copytree(src, dst)
    weights = next(dst.glob("weights.msgpack.*"))
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0xFF
    weights.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("command", ["run", "montecarlo", "train"])
def test_an_output_path_that_cannot_be_a_folder_is_refused_before_any_work(tmp_path, capsys, nothing_starts, command):
    (tmp_path / "file").write_text("x")
    argv = {"run": ["run", str(REPO_ROOT / "scenarios" / "stand.yaml"), "--no-progress"],
            "montecarlo": ["montecarlo", str(HOLD), "--spec", str(PUSH_RECOVERY_SPEC), "--no-progress"],
            "train": ["train", "--dataset", str(tmp_path / "absent.npz"), "--config", "small"]}[command]
    line = _one_line_error(argv + ["--out", str(tmp_path / "file")], capsys)
    assert line == f"dynaflow: error: --out: {tmp_path / 'file'} is an existing file, expected a folder (or a path to make one at)"
    line = _one_line_error(argv + ["--out", str(tmp_path / "file" / "out")], capsys)
    assert line.endswith(f"cannot create {tmp_path / 'file' / 'out'}: {tmp_path / 'file'} is a file, not a folder")


def test_a_checkpoint_of_another_kind_or_with_corrupt_weights_is_refused_before_any_output(tmp_path, capsys, nothing_starts):
    scenario = REPO_ROOT / "scenarios" / "push_recovery.yaml"
    out = tmp_path / "out"
    corrupt = _corrupt_copy(REPO_ROOT / "models" / "checkpoints" / "dynaflow_go1", tmp_path / "corrupt")
    for checkpoint, expected in [(corrupt, "sha256 does not match checkpoint.json (corrupted or replaced file)"),
                                 (REPO_ROOT / "models" / "checkpoints" / "id_go1", "a checkpoint of kind 'dynaflow_inverse_dynamics', "
                                  "expected a DynaFlow flow model")]:
        (tmp_path / "mc.yaml").write_text(f"trials: 2\nmethods: {{dynaflow: {checkpoint}}}\n")
        line = _one_line_error(["montecarlo", str(scenario), "--spec", str(tmp_path / "mc.yaml"), "--out", str(out),
                                "--no-progress"], capsys)
        assert f"mc.yaml: methods.dynaflow: {checkpoint}" in line and expected in line, line
        line = _one_line_error(["run", str(scenario), "--out", str(out), "--no-progress", "--set",
                                f"controller.planner.checkpoint={checkpoint}"], capsys)
        assert "controller.planner.checkpoint: " in line and expected in line, line
        assert not out.exists()


def test_a_dataset_of_another_format_is_named_without_numpys_pickle_advice(tmp_path, capsys):
    line = _one_line_error(["train", "--dataset", str(REPO_ROOT / "README.md"), "--config", "small",
                            "--out", str(tmp_path / "out")], capsys)
    assert line == (f"dynaflow: error: {REPO_ROOT / 'README.md'}: not a .npz dataset (a .npz is a zip archive of numpy "
                    "arrays; this file starts with b'# dy')")
    assert not (tmp_path / "out").exists()


def test_an_error_quoting_a_huge_key_is_one_bounded_line(tmp_path, capsys, nothing_starts):
    path = tmp_path / "s.yaml"
    path.write_text("? " + "k" * 500_000 + "\n: 1\n")  # an explicit key: YAML limits implicit ones to 1024 characters
    line = _one_line_error(["run", str(path), "--out", str(tmp_path / "out")], capsys)
    assert len(line) < 400 and "(500,000 characters): unknown key" in line, line[:400]


# -------------------------------------------------------------------------------------- value-level fuzz

VALUE_FUZZ_CASES, VALUE_FUZZ_BUDGET_S = 600, 25.0  # as many as fit the budget (~250 on the 2-core machine)


def test_value_fuzz_of_every_shipped_file_is_refused_in_one_line_or_accepted(tmp_path):
    """Mutated values of every shipped scenario, spec and training config through `dynaflow run / montecarlo / train`
    up to where the work starts (tests/value_fuzz.py; `python benchmarks/value_fuzz.py` also runs the work)."""
    import value_fuzz

    outcomes = value_fuzz.run(VALUE_FUZZ_CASES, seed=33, root=tmp_path, budget_s=VALUE_FUZZ_BUDGET_S)
    summary = value_fuzz.tally(outcomes)
    print(f"value fuzz: {summary}")
    bad = [o for o in outcomes if o.result not in ("refused", "accepted")]
    assert not bad, bad[:5]
    assert summary["cases"] >= 60 and summary["files"] == {}  # nothing is written before the work starts
    for kind, counts in summary["by_kind"].items():
        assert counts.get("refused", 0) > 0.5 * sum(counts.values()) and counts.get("accepted", 0) > 0, (kind, counts)
