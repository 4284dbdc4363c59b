"""The Optuna search spaces (sweeps/<method>.yaml, platform/sweep.py): one per method, each
parameter a real one of its method with a non-empty range; bad spaces stop in one line."""
import pytest

from agents.params import PARAMS
from platform.sweep import SweepError, distributions, load_space


@pytest.mark.parametrize("method", sorted(PARAMS))
def test_every_method_has_a_space_of_its_own_parameters(method):
    space = distributions(load_space(method), f"sweeps/{method}.yaml")
    assert space and all(key.startswith("method.") for key in space)


@pytest.mark.parametrize("space, message", [
    ({"method.lr": "interval(1e-3, 1e-4)"}, "low <= high"),
    ({"method.lr": "0.1"}, "is a fixed value, not a sweep"),
    ({"method.lr": "choice(1)"}, "is an empty range"),
    ({"method.lr": "interval(1,"}, "method.lr=interval(1,"),
])
def test_a_bad_range_stops_in_one_line(space, message):
    with pytest.raises(SweepError) as stopped:
        distributions(space)
    assert message in str(stopped.value) and "\n" not in str(stopped.value)


def test_an_unknown_parameter_names_the_method_file(tmp_path, monkeypatch):
    from platform import sweep

    (tmp_path / "sac.yaml").write_text("method.learning_rte: interval(1e-4, 1e-3)\n")
    monkeypatch.setattr(sweep, "SWEEPS_DIR", tmp_path)
    with pytest.raises(SweepError, match="method.learning_rte is not a parameter of sac"):
        load_space("sac")
