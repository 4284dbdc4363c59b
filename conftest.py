"""Makes ``platform`` the project package even if pytest imported the standard library's first."""
import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
if not str(getattr(sys.modules.get("platform"), "__file__", "")).startswith(str(ROOT)):
    sys.modules.pop("platform", None)
    sys.path.insert(0, str(ROOT))
    importlib.import_module("platform")


def pytest_configure(config):
    # `make test` runs two pytest workers on two cores: one torch/OpenMP thread each (and in the
    # platform subprocesses they start), or the spinning thread pools slow both workers down.
    import os

    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ["OMP_NUM_THREADS"] = "1"
        import torch

        torch.set_num_threads(1)


# The modules that take longest (minutes of real runs), longest first: `make test`'s two workers take
# whole files in collection order (--no-loadscope-reorder), and a long file collected last would run
# alone at the end.
LONGEST_FIRST = ("test_learning.py", "test_learning_demos.py", "test_cgthwm.py", "test_slurm.py",
                 "test_curriculum.py", "test_report.py", "test_sweep.py", "test_ui.py", "test_reproducible.py",
                 "test_schema.py", "test_demos_maniskill.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's own order kept
