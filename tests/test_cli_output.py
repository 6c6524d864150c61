"""Quiet, portable output: no notice about mjx's absent warp backend, no machine paths in help texts."""

import argparse
import re
import subprocess
import sys

from dynaflow_drake.cli import build_parser
from dynaflow_drake.robot.config import REPO_ROOT

ABSOLUTE_PATH = re.compile(r"(?:^|[\s(='\"])(/[\w.~-]+/\S*|~/\S*)")


def _help_texts(parser, name="dynaflow"):
    yield name, parser.format_help()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, subparser in action.choices.items():
                yield from _help_texts(subparser, f"{name} {sub}")


def test_help_texts_have_no_absolute_paths():
    texts = dict(_help_texts(build_parser()))
    assert len(texts) > 20 and "dynaflow mocap retarget" in texts
    assert "mocap/dog_run01_joint_pos.txt" in texts["dynaflow mocap retarget"]
    found = {name: ABSOLUTE_PATH.findall(text) for name, text in texts.items()}
    assert not {name: paths for name, paths in found.items() if paths}


def test_importing_mjx_prints_no_warp_notice():
    res = subprocess.run([sys.executable, "-c", "import dynaflow_drake.physics.mjx_import"], capture_output=True,
                         text=True, cwd=REPO_ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "warp" not in res.stdout + res.stderr, res.stdout + res.stderr
