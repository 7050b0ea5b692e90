"""What a fresh interpreter's start-up leaves (issue 25): torch and typer imported with the
collector paused and their objects frozen, no OpenCV for a worker's model stack, the final
collection skipped at exit; each in a real subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _child(code: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc


_STACK = """
import gc, json, sys
from vilam_viz.config import load_config
from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
from vilam_viz.evaluate.episode import MethodStacks
before = gc.get_freeze_count()
cfg = load_config(EvaluateConfig, None, [], preset=EVALUATE_PRESET)
stack = MethodStacks().get(cfg, "vilam")
print(json.dumps({"before_torch": before, "frozen": gc.get_freeze_count(),
                  "enabled": gc.isenabled(), "cv2": "cv2" in sys.modules,
                  "torch": "torch" in sys.modules, "methods": stack.methods}))
"""


def test_a_worker_stack_freezes_torch_and_imports_no_opencv() -> None:
    """Building the ViLAM stack in a fresh interpreter imports torch through the models package
    (frozen: well over 100,000 objects the collector no longer walks, the collector on again) and
    never imports OpenCV, which only the per-frame functions call."""
    report = json.loads(_child(_STACK).stdout.strip().splitlines()[-1])
    assert report["methods"] == ["vilam"] and report["torch"], report
    assert report["before_torch"] == 0, report  # nothing frozen before torch
    assert report["frozen"] > 100_000, report
    assert report["enabled"] is True, report
    assert report["cv2"] is False, report


def test_the_cli_imports_typer_frozen() -> None:
    """Importing the CLI (what `vilam-viz` does first) leaves typer's objects frozen."""
    code = "import gc, sys, vilam_viz.cli; print(gc.get_freeze_count(), 'typer' in sys.modules)"
    count, typer = _child(code).stdout.split()
    assert int(count) > 10_000 and typer == "True"


_IMPORT_FROZEN = """
import gc, json, sys
from vilam_viz.lazy import import_frozen
assert "fractions" not in sys.modules
module = import_frozen("fractions")
first = gc.get_freeze_count()
gc.unfreeze()
again = import_frozen("fractions")  # already imported: returned as it is, nothing frozen
second = gc.get_freeze_count()
gc.disable()
import_frozen("decimal")
print(json.dumps({"name": module.__name__, "same": again is module, "first": first,
                  "second": second, "enabled_after_disabled": gc.isenabled()}))
"""


def test_import_frozen_freezes_once_and_keeps_the_collector_state() -> None:
    """`import_frozen` imports and freezes; a module already imported is returned without a
    freeze; a collector the caller had disabled stays disabled."""
    report = json.loads(_child(_IMPORT_FROZEN).stdout.strip().splitlines()[-1])
    assert report["name"] == "fractions" and report["same"] is True, report
    assert report["first"] > 0 and report["second"] == 0, report
    assert report["enabled_after_disabled"] is False, report


_EXIT = """
import gc, os
gc.disable()
{imp}
class Cycle:
    def __del__(self):
        os.write(1, b"collected\\n")
a = Cycle()
a.me = a
del a
"""


def test_importing_the_package_skips_the_final_collection_at_exit() -> None:
    """A cycle left as garbage is collected by the interpreter's final collection (its `__del__`
    runs) unless vilam_viz was imported, whose atexit `gc.freeze` makes the exit skip it."""
    assert _child(_EXIT.format(imp="")).stdout == "collected\n"  # the control: Python's own exit
    assert _child(_EXIT.format(imp="import vilam_viz")).stdout == ""
