"""The parts of the TD-MPC2 parity harness that run without the official code: the name map onto
the official state-dict keys and the tracer that reads MPPI's mean and std inside its loop."""
import torch

from agents.common.planner import MPPI
from platform.bench.official_tdmpc2_harness import trace_after
from platform.bench.parity import build_agent, official_state


def official_layout() -> dict[str, tuple]:
    """The official model's state-dict keys and shapes at size 5 for 43 -> 7 (nicklashansen/tdmpc2
    at e9f5932: NormedLinear = weight, bias, ln.weight, ln.bias; the Q ensemble stacked on dim 0)."""
    layout = {}

    def normed(prefix, out, inp, members=()):
        layout.update({f"{prefix}.weight": (*members, out, inp), f"{prefix}.bias": (*members, out),
                       f"{prefix}.ln.weight": (*members, out), f"{prefix}.ln.bias": (*members, out)})

    normed("_encoder.state.0", 256, 43)
    normed("_encoder.state.1", 512, 256)
    for i, inp in enumerate((519, 512, 512)):
        normed(f"_dynamics.{i}", 512, inp)
    for head, out, inp in (("_reward", 101, 519), ("_pi", 14, 512)):
        normed(f"{head}.0", 512, inp)
        normed(f"{head}.1", 512, 512)
        layout |= {f"{head}.2.weight": (out, 512), f"{head}.2.bias": (out,)}
    for prefix in ("_Qs.params", "_detach_Qs_params", "_target_Qs_params"):
        normed(f"{prefix}.0", 512, 519, (5,))
        normed(f"{prefix}.1", 512, 512, (5,))
        layout |= {f"{prefix}.2.weight": (5, 101, 512), f"{prefix}.2.bias": (5, 101)}
    return layout


def test_our_weights_map_onto_every_official_key_with_its_shape():
    torch.set_default_dtype(torch.float32)
    agent = build_agent()
    state = official_state(agent.model)
    assert {k: tuple(v.shape) for k, v in state.items()} == official_layout()
    # the ensemble's weights are transposed, not reshaped: member 3's first Q layer, row 5
    ours = agent.model._Qs.layers[0].linear.weight[3, :, 5]
    assert torch.equal(state["_Qs.params.0.weight"][3, 5], ours)
    # randomised: no bias, gain or head left at its constant initial value, targets apart from online
    assert all(v.unique().numel() > 1 for v in state.values())
    assert not torch.equal(state["_Qs.params.2.weight"], state["_target_Qs_params.2.weight"])


def test_the_tracer_reads_mean_and_std_after_every_mppi_iteration():
    torch.set_default_dtype(torch.float32)
    agent = build_agent()
    agent.planner.cfg.iterations, agent.planner.cfg.num_samples = 3, 64
    agent.planner.cfg.num_elites, agent.planner.cfg.num_pi_trajs = 8, 4
    record = []
    with trace_after(MPPI.search, "std = torch.maximum(new_std", ("mean", "std"), record), torch.no_grad():
        agent.plan(agent.model.encode(torch.randn(1, 43)), explore=False)
    assert len(record) == 3
    assert torch.equal(record[-1]["mean"], agent.planner.previous_mean["eval"])
    assert not torch.equal(record[0]["mean"], record[1]["mean"])
    assert (record[-1]["std"] >= agent.planner.cfg.min_std).all()


def test_the_floor_records_every_matrix_product_of_a_forward_and_backward_pass():
    from platform.bench.matmul_floor import flops, record, replayer

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(16, 8), torch.nn.Linear(8, 4))
    x = torch.randn(32, 16)  # no gradient: layer 1's input gradient is never computed
    products = record(lambda: net(x).sum().backward())
    # forward: 2 addmm; backward: both weight gradients and layer 2's input gradient
    assert sorted(kind for kind, _ in products) == ["addmm", "addmm", "mm", "mm", "mm"]
    assert flops(products) == 2 * (32 * 16 * 8 + 32 * 8 * 4 + 4 * 32 * 8 + 32 * 4 * 8 + 8 * 32 * 16)
    assert record(replayer(products)) == products  # the floor's replay runs exactly these, nothing else
