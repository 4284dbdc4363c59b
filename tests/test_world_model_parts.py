"""The shared world-model parts (agents/common) and the TD-MPC2 / TD-MPC agents built on them."""
import copy

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn as nn
from omegaconf import OmegaConf

from agents.common.buffer import ReplayBuffer
from agents.common.math import TwoHot, symexp, symlog
from agents.common import fused
from agents.common.nets import Dropout, Mish, Pair, SimNorm, concat, mlp, param_count, soft_update, two_members
from agents.common.planner import MPPI, MPPIConfig

OBS = gym.spaces.Dict({"state": gym.spaces.Box(-np.inf, np.inf, (43,), np.float32)})
ACTIONS = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)


def method_params(name: str, **overrides) -> dict:
    params = OmegaConf.to_container(OmegaConf.load(f"conf/method/{name}.yaml"))
    params.update(episode_length=100) if name == "tdmpc2" else None
    params.update(overrides)
    return params


def test_symlog_inverts_symexp_and_keeps_sign():
    x = torch.tensor([-1e4, -3.0, -1e-3, 0.0, 1e-3, 3.0, 1e4])
    torch.testing.assert_close(symexp(symlog(x)), x, rtol=1e-5, atol=1e-6)
    assert torch.equal(torch.sign(symlog(x)), torch.sign(x))
    assert torch.all(symlog(x[1:]) > symlog(x[:-1]))


def test_two_hot_round_trip_and_support():
    two_hot = TwoHot(101, -10, 10)
    x = torch.cat([torch.linspace(-500, 500, 2001), torch.tensor([0.0, 1e-4, -7.3])]).unsqueeze(-1)
    target = two_hot.encode(x)
    assert target.shape == (len(x), 101)
    torch.testing.assert_close(target.sum(-1), torch.ones(len(x)))
    assert ((target > 0).sum(-1) <= 2).all()                     # at most two neighbouring bins
    logits = torch.log(target.clamp_min(1e-30))
    torch.testing.assert_close(two_hot.decode(logits), x, rtol=1e-4, atol=1e-4)
    # beyond the support (|symlog x| > 10) values saturate at the end bins
    assert torch.allclose(two_hot.decode(torch.log(two_hot.encode(torch.tensor([[1e6]])).clamp_min(1e-30))),
                          symexp(torch.tensor([[10.0]])))
    # the cross-entropy is lowest at the right answer
    losses = [float(two_hot.cross_entropy(logits[1500:1501], torch.tensor([[v]]))) for v in (0.0, 250.0, 400.0)]
    assert losses[1] < min(losses[0], losses[2])


def test_fused_two_hot_decoding_matches_the_torch_ops(monkeypatch):
    """The CPU kernel (no gradient: planning, TD targets) against softmax, weights, sum and symexp
    in torch, on logits spread wide (decoded values across the support and at its ends), an
    ensemble's leading dims, and a NaN row that must stay NaN in its own row only."""
    two_hot = TwoHot(101, -10, 10)
    logits = torch.cat([torch.randn(2, 300, 101) * 3, torch.randn(2, 1, 101) * 40], dim=1)
    logits[1, 5] = torch.linspace(-600, 600, 101)  # (almost) all the weight on the top bin
    logits[0, 7, 3] = float("nan")
    with torch.no_grad():
        ours = two_hot.decode(logits)
        with monkeypatch.context() as patch:
            patch.setattr(fused, "usable", lambda x: False)
            reference = two_hot.decode(logits)
    assert ours.shape == reference.shape == (2, 301, 1)
    assert ours[0, 7].isnan().all() and ours.isnan().sum() == 1
    finite = reference.isfinite()
    torch.testing.assert_close(ours[finite], reference[finite], rtol=2e-5, atol=1e-5)
    torch.testing.assert_close(ours[1, 5], symexp(torch.tensor([10.0])), rtol=1e-5, atol=0)
    # with a gradient to take, decoding stays on the differentiable torch ops
    grad_logits = logits[1].clone().requires_grad_()
    two_hot.decode(grad_logits).sum().backward()
    assert grad_logits.grad.isfinite().all()


def test_simnorm_sums_to_one_per_group():
    z = SimNorm(8)(torch.randn(4, 3, 512) * 5)
    groups = z.reshape(4, 3, 64, 8)
    torch.testing.assert_close(groups.sum(-1), torch.ones(4, 3, 64))
    assert (z >= 0).all()


def test_mish_matches_torch_in_value_and_gradient_and_leaves_its_input_alone():
    """Our Mish (one exp, in-place steps) against F.mish, both paths: with a gradient (the custom
    backward) and without (planning), over the range a LayerNorm output reaches and past the cap at 20."""
    x = torch.cat([torch.linspace(-30, 30, 601), torch.randn(4000) * 4]).reshape(-1, 43)
    kept = x.clone()
    with torch.no_grad():
        torch.testing.assert_close(Mish()(x), torch.nn.functional.mish(x), rtol=1e-5, atol=1e-6)
    assert torch.equal(x, kept)
    ours, reference = x.clone().requires_grad_(), x.clone().requires_grad_()
    grad = torch.randn_like(x)
    Mish()(ours).backward(grad)
    torch.nn.functional.mish(reference).backward(grad)
    torch.testing.assert_close(ours.grad, reference.grad, rtol=1e-5, atol=1e-5)
    assert torch.equal(ours.detach(), kept)


def _forward_backward(net, x, grad, **kwargs):
    net.zero_grad()
    x = x.clone().requires_grad_()
    torch.manual_seed(1)  # the same dropout masks on both paths
    out = net(x, **kwargs)
    out.backward(grad)
    return [out, x.grad, *(p.grad for p in net.parameters() if p.grad is not None)]


def test_fused_layer_norm_mish_matches_the_torch_ops_in_value_and_gradient(monkeypatch):
    """The CPU kernel (fused.py: the linear bias, LayerNorm and Mish) against the torch ops, through
    a single network, two members of an ensemble, and an ensemble with dropout active: outputs and
    the gradients of input, weights, linear biases, gains and biases. Gains up to 15 push
    pre-activations past Mish's cap at 20 and far below zero."""
    assert fused.usable(torch.zeros(1)), "the kernel must build on every CI machine"
    gomp = {line.split()[-1] for line in open("/proc/self/maps") if "libgomp" in line}
    assert len(gomp) == 1, f"the kernel must share torch's OpenMP runtime, not bring its own: {gomp}"
    torch.manual_seed(0)
    for kwargs, dropout in (({}, 0.0), ({"members": torch.tensor([3, 1])}, 0.0), ({}, 0.3)):
        members = 5 if kwargs or dropout else None
        net = mlp(43, [384, 37], 8, members=members, dropout=dropout)  # 37: the vector loops' scalar tail
        with torch.no_grad():
            for block in net.layers[:-1]:
                block.linear.bias.normal_(0, 1)
                block.norm.weight.uniform_(-15, 15)
                block.norm.bias.normal_(0, 2)
        x = torch.randn(3, 100, 43)
        lead = (2,) if kwargs else (members,) if members else ()  # the members the output holds
        grad = torch.randn(*lead, 3, 100, 8)
        ours = _forward_backward(net, x, grad, **kwargs)
        with monkeypatch.context() as patch:
            patch.setattr(fused, "usable", lambda x: False)
            reference = _forward_backward(net, x, grad, **kwargs)
            assert len(ours) == len(reference) == 2 + 2 * 4 + 2  # out, x, each block's 4 parameters, the head's 2
        for a, b in zip(ours, reference):
            a, b = a.detach(), b.detach()
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))
        with torch.no_grad():  # the planning path: no autograd record
            torch.manual_seed(1)
            torch.testing.assert_close(net(x, **kwargs), ours[0], rtol=1e-6, atol=1e-6)
        if dropout:
            net.eval()
            with torch.no_grad():
                assert not torch.allclose(net(x), ours[0]), "dropout was active in training"


@pytest.mark.parametrize("group", [8, 5])  # TD-MPC2's (the kernel's loops specialised for it), and any other
def test_fused_layer_norm_simnorm_matches_the_torch_ops_in_value_and_gradient(monkeypatch, group):
    """A latent's output layer (the linear bias, LayerNorm, SimNorm) as one kernel: in planning, on
    per-row inputs and on a shared latent with per-row actions (``concat``'s pair); in training, its
    gradient to the input and to every parameter (the linear bias, LayerNorm's gain and bias)."""
    torch.manual_seed(0)
    dim = group * 17  # 17 groups: an odd count, past a vector's width
    net = mlp(43 + 7, [64], dim, out_act=SimNorm(group))
    with torch.no_grad():
        out = net.layers[-1]
        out.linear.bias.normal_(0, 1)
        out.norm.weight.uniform_(-15, 15)
        out.norm.bias.normal_(0, 2)
    z, a = torch.randn(1, 43), torch.rand(300, 7) * 2 - 1
    for x in (torch.randn(3, 100, 50), concat(z, a)):
        with torch.no_grad():
            ours = net(x)
            with monkeypatch.context() as patch:
                patch.setattr(fused, "usable", lambda x: False)
                reference = net(x if isinstance(x, torch.Tensor) else torch.cat([z.expand(300, -1), a], -1))
        assert ours.shape == reference.shape
        torch.testing.assert_close(ours, reference, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(ours.reshape(-1, 17, group).sum(-1), torch.ones(ours.numel() // dim, 17))
    x, weight = torch.randn(2, 40, 50), torch.randn(2, 40, dim)  # a weighted sum: softmax rows sum to 1
    gradients = []
    for use_kernel in (True, False):
        with monkeypatch.context() as patch:
            if not use_kernel:
                patch.setattr(fused, "usable", lambda x: False)
            net.zero_grad()
            leaf = x.clone().requires_grad_(True)
            value = net(leaf)
            (value * weight).sum().backward()
            gradients.append([value.detach(), leaf.grad, *(p.grad for p in out.parameters())])
    assert len(gradients[0]) == 2 + 4  # the value, x, the linear weight and bias, LayerNorm's gain and bias
    for ours, reference in zip(*gradients):
        torch.testing.assert_close(ours, reference, rtol=1e-4, atol=1e-5 * float(reference.abs().max()))


@pytest.mark.parametrize("kind", ["fused ensemble with dropout", "torch-ops ensemble", "fused network"])
def test_a_latent_action_pair_is_the_concatenation_in_value_and_gradient(kind):
    """(z, a) into a first layer (the policy objective's Q) multiplies each part by its own columns:
    the values and the gradients of z, a and the weights must be the concatenation's. Detached (the
    policy objective), the parameters get no gradient and z's and a's are the same."""
    torch.manual_seed(0)
    net = {"fused ensemble with dropout": lambda: mlp(20 + 7, [64, 64], 11, members=5, dropout=0.3),
           "torch-ops ensemble": lambda: mlp(20 + 7, [64], 1, act=nn.ELU, norm=False, members=2),
           "fused network": lambda: mlp(20 + 7, [64, 64], 11)}[kind]()
    with torch.no_grad():  # non-trivial gains and biases, so a wrong input gradient shows
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.5)
    members = torch.tensor([3, 1]) if "dropout" in kind else None
    z, a = torch.randn(3, 40, 20), torch.rand(3, 40, 7) * 2 - 1
    results = []
    for pair, detach in ((False, False), (True, False), (True, True)):
        net.zero_grad(set_to_none=True)
        zg, ag = z.clone().requires_grad_(), a.clone().requires_grad_()
        torch.manual_seed(1)  # the same dropout masks
        out = net(Pair(zg, ag) if pair else torch.cat([zg, ag], -1), members, detach=detach)
        out.pow(2).sum().backward()
        grads = [p.grad for p in net.parameters()]
        assert all(g is None for g in grads) if detach else all(g is not None for g in grads)
        results.append([out, zg.grad, ag.grad, *grads])
    for result in results[1:]:
        for ours, reference in zip(result, results[0]):
            if ours is not None:
                torch.testing.assert_close(ours, reference, rtol=1e-4, atol=1e-5 * float(reference.abs().max()))


def test_concat_keeps_a_shared_latent_apart_and_refuses_shapes_that_do_not_match():
    z, a = torch.randn(1, 4), torch.randn(6, 2)
    assert concat(z.expand(6, -1), a).shape == (6, 6)
    pair = concat(z, a)
    assert isinstance(pair, Pair) and pair.shared and pair.z is z and pair.a is a
    with pytest.raises(ValueError, match="must match a's rows or be one row"):
        concat(torch.randn(3, 4), a)
    with pytest.raises(ValueError, match="an ensemble layer takes a .* pair only with a latent per action"):
        mlp(6, [8], 1, members=2)(concat(z, a))


def test_two_members_view_the_same_weights_that_their_indices_select():
    """A Q of two members by two_members' slice (ascending, a view) gives the members' outputs that
    index_select's copies give, in ascending order; both orders of the indices give the same slice."""
    net = mlp(20 + 7, [64, 64], 11, members=5)
    x = torch.randn(40, 27)
    assert two_members(torch.tensor([3, 1])) == two_members(torch.tensor([1, 3])) == slice(1, 4, 2)
    with torch.no_grad():
        torch.testing.assert_close(net(x, two_members(torch.tensor([4, 0]))), net(x, torch.tensor([0, 4])),
                                   rtol=0, atol=0)


def test_fused_layer_norm_mish_keeps_a_nan_row_to_itself():
    """A NaN (a diverged model) stays NaN in its own row, as in torch, so the planner's nan_to_num
    still sees it; the other rows are untouched by it."""
    x, lbias, gain, bias = torch.randn(4, 384), torch.randn(384), torch.ones(384), torch.zeros(384)
    x[2, 7] = float("nan")
    y = fused.linear_bias_layer_norm_mish(x, lbias, gain, bias)
    assert y[2].isnan().all() and y[[0, 1, 3]].isfinite().all()
    torch.testing.assert_close(y[[0, 1, 3]], fused.linear_bias_layer_norm_mish(x[[0, 1, 3]], lbias, gain, bias))


def test_a_kernel_that_cannot_build_warns_with_the_fix_and_the_torch_ops_take_over(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    fused.library.cache_clear()
    try:
        with pytest.warns(UserWarning, match="Fix: install a C compiler"):
            assert not fused.usable(torch.zeros(1))
        assert not list(tmp_path.rglob("*.so"))  # no half-built library left to load next time
        net = mlp(5, [16], 3)
        assert net(torch.randn(4, 5)).isfinite().all()
    finally:
        fused.library.cache_clear()


def test_dropout_draws_independent_bernoulli_drops_and_scales_what_it_keeps():
    """Our dropout's geometric gaps against nn.Dropout's definition: the drop rate, drops independent
    of their neighbours (pairs at rate p^2), kept values scaled by 1 / (1 - p), the gradient through
    the same mask, and nothing dropped in evaluation mode."""
    p, n = 0.01, 4_000_000
    dropout = Dropout(p)
    x = torch.ones(2, n // 2, requires_grad=True)
    y = dropout(x)
    dropped = (y == 0).flatten()
    sd = (p * (1 - p) / n) ** 0.5
    assert abs(dropped.float().mean().item() - p) < 5 * sd
    assert abs((dropped[1:] & dropped[:-1]).float().mean().item() - p * p) < 5 * (p * p / n) ** 0.5
    assert dropped[-n // 100:].any()  # the last part of the tensor gets its drops too
    torch.testing.assert_close(y[y != 0], torch.full_like(y[y != 0], 1 / (1 - p)))
    y.sum().backward()
    assert torch.equal(x.grad, y.detach())
    assert not torch.equal(dropout(x), y)  # a fresh mask each call
    assert dropout.eval()(x) is x
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        Dropout(1.0)


def test_parameter_counts_match_the_official_sizes():
    from agents.tdmpc2 import MODEL_SIZES, WorldModel

    params = method_params("tdmpc2")
    counts = {}
    for size in (1, 5, 19, 48):
        with torch.device("meta"):  # shapes only: no memory for the large sizes
            counts[size] = param_count(WorldModel(43, 7, params | MODEL_SIZES[size]))
    assert abs(counts[5] - 5.0e6) < 0.05e6, counts            # 4.97M, as the official size 5
    assert 1.0e6 < counts[1] < 1.3e6 and 17e6 < counts[19] < 20e6 and 45e6 < counts[48] < 50e6, counts


def test_ensemble_members_are_independent_networks():
    ensemble = mlp(10, [32, 32], 3, members=4)
    x = torch.randn(6, 10)
    out = ensemble(x)
    assert out.shape == (4, 6, 3)
    for k in range(4):  # member k alone gives member k's output
        torch.testing.assert_close(ensemble(x, torch.tensor([k]))[0], out[k])
    assert not torch.allclose(out[0], out[1])


def test_the_world_model_switches_modes_as_nn_module_does_and_drops_out_only_while_it_learns(monkeypatch):
    """WorldModel.train sets the flags itself (nn.Module.train was ~0.4 ms a switch): every module
    flips, and a deep copy's (MoDem's cloned policy) apart from the original's; the Q ensemble's
    dropout draws masks inside an update and nowhere else, and the update leaves the model in eval mode."""
    from agents import make_agent

    agent = make_agent("tdmpc2", OBS, ACTIONS, method_params("tdmpc2", model_size=1, batch_size=8, seed_steps=20),
                       seed=0)
    model = agent.model
    assert not any(m.training for m in model.modules()), "the agent plans in eval mode"
    assert model.train() is model and all(m.training for m in model.modules())
    clone = copy.deepcopy(model).eval()
    assert all(m.training for m in model.modules()) and not any(m.training for m in clone.modules())
    model.eval()
    masks = []
    monkeypatch.setattr(Dropout, "mask", lambda self, x, mask=Dropout.mask: masks.append(x.shape) or mask(self, x))
    _fill(agent, 40, episode=20)
    agent.act({"state": np.zeros(43, np.float32)}, explore=True)
    assert masks == [], "no dropout while planning"
    agent.update()
    # the Q ensemble's first layer in the model loss (3 x 8 rows) and in the policy objective (4 x 8),
    # both in training mode as in the official update; the TD targets run in eval mode
    assert masks == [(2, 24, 384), (2, 32, 384)]
    assert not any(m.training for m in model.modules())


def test_target_ema_moves_by_tau():
    online, target = mlp(4, [8], 2), mlp(4, [8], 2)
    before = [p.clone() for p in target.parameters()]
    soft_update(target, online, 0.01)
    for b, t, o in zip(before, target.parameters(), online.parameters()):
        torch.testing.assert_close(t, 0.99 * b + 0.01 * o)


class QuadraticToy:
    """A toy world: the latent never moves, reward -|a - a*|^2, no value. The best plan repeats a*."""

    best = torch.tensor([0.6, -0.3])

    def next(self, z, a):
        return z.expand(*a.shape[:-1], z.shape[-1])

    def reward(self, z, a):
        return -((a - self.best) ** 2).sum(-1, keepdim=True)

    def pi(self, z):
        return torch.zeros(z.shape[0], 2), None

    def Q(self, z, a, reduce):
        return torch.zeros(z.shape[0], 1)


def test_mppi_finds_the_optimum_of_a_known_quadratic():
    torch.manual_seed(0)
    for config in (MPPIConfig(), MPPIConfig(momentum=0.1, horizon=5)):  # TD-MPC2's, TD-MPC's
        planner = MPPI(config, action_dim=2, discount=0.99)
        planner.reset("eval")
        action = planner.plan(QuadraticToy(), torch.zeros(1, 4), "eval", explore=False)
        plan = planner.previous_mean["eval"]                           # (H, 2): every step near a*
        assert torch.allclose(plan, QuadraticToy.best.expand_as(plan), atol=0.05), plan
        assert torch.allclose(action, QuadraticToy.best, atol=0.15), action  # one elite's first action
        # warm start: the next plan starts from the shifted mean and stays at the optimum
        planner.plan(QuadraticToy(), torch.zeros(1, 4), "eval", explore=False)
        plan = planner.previous_mean["eval"]
        assert torch.allclose(plan, QuadraticToy.best.expand_as(plan), atol=0.05), plan


def _fill(buffer_or_agent, steps: int, episode: int, seed: int = 0, reward_scale: float = 1.0):
    rng = np.random.default_rng(seed)
    obs = {"state": rng.standard_normal(43).astype(np.float32)}
    for i in range(steps):
        next_obs = {"state": rng.standard_normal(43).astype(np.float32)}
        args = (obs, rng.uniform(-1, 1, 7).astype(np.float32), reward_scale * float(rng.standard_normal()), next_obs)
        done = (i + 1) % episode == 0
        if isinstance(buffer_or_agent, ReplayBuffer):
            buffer_or_agent.add(*args, done)
        else:
            buffer_or_agent.observe(*args, False, done, {})
        obs = {"state": rng.standard_normal(43).astype(np.float32)} if done else next_obs


@pytest.mark.parametrize("mode", [torch.enable_grad, torch.no_grad, torch.inference_mode])
def test_the_floor_records_every_product_in_every_grad_mode(mode):
    """The bench's floor counts every product: under inference mode linear reaches the recorder whole,
    before it decomposes into mm or addmm."""
    from platform.bench.matmul_floor import flops, record

    torch.manual_seed(0)
    net, ensemble = mlp(10, [32, 32], 5), mlp(10, [32], 3, members=2)
    x = torch.randn(4, 7, 10)  # 28 rows
    with mode():
        products = record(lambda: (net(x), ensemble(x)))
    assert flops(products) == 2 * 28 * (10 * 32 + 32 * 32 + 32 * 5) + 2 * 2 * 28 * (10 * 32 + 32 * 3)


def test_replay_samples_whole_sub_trajectories_of_one_episode():
    buffer = ReplayBuffer(50, {"state": (2,)}, 1, horizon=3, seed=0)
    for episode in range(9):  # wraps the 50 slots; episodes of 7 transitions, 8 observations
        for t in range(7):
            obs, next_obs = {"state": np.array([episode, t])}, {"state": np.array([episode, t + 1])}
            buffer.add(obs, np.array([t]), float(10 * episode + t), next_obs, done=t == 6)
    batch = buffer.sample(512)
    states = batch["obs"]["state"].numpy()                                   # (4, 512, 2)
    assert (states[..., 0] == states[:1, :, 0]).all()                        # one episode each
    assert (np.diff(states[..., 1], axis=0) == 1).all()                      # consecutive steps
    np.testing.assert_array_equal(batch["action"][..., 0].numpy(), states[:-1, :, 1])
    np.testing.assert_array_equal(batch["reward"][..., 0].numpy(), 10 * states[:-1, :, 0] + states[:-1, :, 1])
    assert states[..., 0].min() >= 3                                         # the oldest were overwritten


@pytest.mark.parametrize("name", ["tdmpc2", "tdmpc"])
def test_checkpoint_round_trip_gives_identical_actions_and_updates(name, tmp_path):
    from agents import make_agent
    from agents.common.checkpoint import load_checkpoint, save_checkpoint

    small = dict(model_size=1, num_samples=64, num_elites=8, batch_size=16, seed_steps=50) if name == "tdmpc2" \
        else dict(num_samples=64, num_elites=8, batch_size=16, seed_steps=50)
    agent = make_agent(name, OBS, ACTIONS, method_params(name, **small), seed=0)
    _fill(agent, 120, episode=40)
    agent.update()
    obs = {"state": np.linspace(-1, 1, 43, dtype=np.float32)}
    save_checkpoint(agent, tmp_path / "agent.pt")
    expected_action, expected_update = agent.act(obs, explore=True), agent.update()

    restored = make_agent(name, OBS, ACTIONS, method_params(name, **small), seed=123)
    load_checkpoint(restored, tmp_path / "agent.pt")
    np.testing.assert_array_equal(restored.act(obs, explore=True), expected_action)
    assert restored.update() == expected_update


def test_a_corrupt_checkpoint_is_refused_with_a_one_line_error(tmp_path):
    from agents import make_agent
    from agents.common.checkpoint import CheckpointError, load_checkpoint

    path = tmp_path / "broken.pt"
    path.write_bytes(b"not a checkpoint")
    agent = make_agent("tdmpc2", OBS, ACTIONS, method_params("tdmpc2", model_size=1), seed=0)
    with pytest.raises(CheckpointError, match="broken.pt.*not a readable checkpoint") as error:
        load_checkpoint(agent, path)
    assert "\n" not in str(error.value)


@pytest.mark.integration
def test_the_compiled_path_plans_and_updates_like_the_eager_one():
    """compile=true (the GPU path, here on the CPU backend) changes speed, not results: with inductor
    drawing random numbers as eager torch does, the same seed gives the same plans and updates. The
    compiled graphs call the fused CPU kernels as operators: the plan's all three, the update's
    losses the LayerNorm+Mish and LayerNorm+SimNorm layers, forward and backward."""
    from agents import make_agent
    from torch._inductor import config as inductor

    tiny = dict(model_size=1, enc_dim=32, mlp_dim=32, latent_dim=16, num_samples=32, num_pi_trajs=4,
                num_elites=4, iterations=2, horizon=2, batch_size=8, seed_steps=20)
    obs = {"state": np.linspace(-1, 1, 43, dtype=np.float32)}
    results = []
    with inductor.patch(fallback_random=True):
        for compile_ in (False, True):
            agent = make_agent("tdmpc2", OBS, ACTIONS, method_params("tdmpc2", compile=compile_, **tiny), seed=0)
            _fill(agent, 60, episode=30)
            torch.manual_seed(1)  # plans first: MPPI's elite choice would amplify float-level drift of updates
            with torch.profiler.profile() as plan_profile:
                actions = [agent.act(obs, explore=explore) for explore in (False, True, True)]
            with torch.profiler.profile() as profile:
                updates = [agent.update() for _ in range(2)]
            results.append((updates, actions))
    assert {"cgthwm::layer_norm_mish", "cgthwm::layer_norm_simnorm", "cgthwm::layer_norm_backward"} \
        <= {e.name for e in profile.events()}
    assert {"cgthwm::layer_norm_mish_inference", "cgthwm::layer_norm_simnorm_inference",
            "cgthwm::two_hot_decode_inference"} <= {e.name for e in plan_profile.events()}
    (eager_updates, eager_actions), (compiled_updates, compiled_actions) = results
    for eager, compiled in zip(eager_updates, compiled_updates):
        assert eager.keys() == compiled.keys()
        np.testing.assert_allclose([compiled[k] for k in eager], list(eager.values()), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(compiled_actions, eager_actions, rtol=1e-4, atol=1e-5)


def test_the_values_tdmpc2_derives_are_filled_in_before_they_are_logged():
    from agents import resolved_params
    from platform.config import apply_budget, compose

    cfg = compose(["method=cgthwm", "budget=smoke"])
    apply_budget(cfg)
    params = resolved_params("cgthwm", OmegaConf.to_container(cfg.method, resolve=True))
    assert (params["enc_dim"], params["mlp_dim"], params["latent_dim"]) == (64, 128, 64)  # smoke's own widths
    assert (params["num_enc_layers"], params["num_q"]) == (2, 2)  # size 1's, filled in
    hour = compose(["method=cgthwm", "budget=cpu_hour"])
    apply_budget(hour)
    widths = resolved_params("cgthwm", OmegaConf.to_container(hour.method, resolve=True))
    assert (widths["enc_dim"], widths["mlp_dim"], widths["latent_dim"]) == (256, 384, 128)  # all size 1's
    assert params["discount"] == 0.95 and params["seed_steps"] == 100  # 100-step episodes; smoke's seed phase
    paper = resolved_params("tdmpc2", OmegaConf.to_container(compose(["method=tdmpc2"]).method, resolve=True))
    assert paper["mlp_dim"] == 512 and paper["seed_steps"] == 1000 and None not in paper.values()
    assert resolved_params("sac", {"learning_rate": 3e-4}) == {"learning_rate": 3e-4}


def test_tdmpc_clamps_each_loss_term_at_1e4_per_sample():
    """Rewards of ~1e6 make every sample's reward loss ~1e12: clamped, it gives the reward head no
    gradient at all, so one update leaves that head exactly as it was."""
    from agents import make_agent

    agent = make_agent("tdmpc", OBS, ACTIONS, method_params("tdmpc", num_samples=64, num_elites=8, batch_size=16,
                                                            seed_steps=50), seed=0)
    _fill(agent, 120, episode=40, reward_scale=1e6)
    reward_head = [p.detach().clone() for p in agent.model._reward.parameters()]
    metrics = agent.update()
    assert metrics["reward_loss"] > 1e4  # logged unclamped
    assert all(torch.equal(before, after) for before, after in zip(reward_head, agent.model._reward.parameters()))
    dynamics = [p.detach().clone() for p in agent.model._dynamics.parameters()]
    agent.update()  # the consistency term is small and still trains the dynamics
    assert not all(torch.equal(b, a) for b, a in zip(dynamics, agent.model._dynamics.parameters()))


def test_the_policy_entropy_is_the_pre_squash_log_probability():
    from agents.common.nets import squashed_gaussian

    mean, log_std, noise = torch.tensor([[0.3, -1.2, 2.0]]), torch.tensor([[-0.5, 0.1, -2.0]]), torch.randn(1, 3)
    action, log_prob = squashed_gaussian(mean, log_std, noise)
    pre_squash = mean + log_std.exp() * noise
    expected = torch.distributions.Normal(mean, log_std.exp()).log_prob(pre_squash).sum(-1, keepdim=True)
    torch.testing.assert_close(log_prob, expected)  # no tanh correction
    torch.testing.assert_close(action, torch.tanh(pre_squash))


def test_the_policy_loss_scales_the_entropy_by_the_action_dimension():
    """The official scaled_entropy: entropy_coef x dim(A) x the pre-squash log-probability, minus scaled Q."""
    import copy

    from agents import make_agent

    agent = make_agent("tdmpc2", OBS, ACTIONS, method_params("tdmpc2", model_size=1, entropy_coef=0.5), seed=0)
    zs = torch.randn(4, 8, 128)
    scale = copy.deepcopy(agent.scale)
    torch.manual_seed(1)
    action, log_prob = agent.model.pi(zs)
    q = agent.model.Q(zs, action, "avg", detach=True)
    scale.update(q[0])
    expected = ((0.5 * 7 * log_prob - scale(q)).mean(dim=(1, 2)) * agent.rho).mean()
    torch.manual_seed(1)
    assert agent._update_pi(zs) == pytest.approx(float(expected), rel=1e-5)


def test_the_q_scale_has_a_floor_of_one():
    from agents.tdmpc2 import RunningScale

    scale = RunningScale(tau=0.5)
    for _ in range(20):
        scale.update(torch.linspace(0, 0.1, 100))  # a 5th-95th percentile range of 0.09
    assert float(scale.value) == pytest.approx(1.0)
    scale.update(torch.linspace(0, 10, 101))  # 9 wide: the EMA moves halfway towards it
    assert float(scale.value) == pytest.approx(5.0)


@pytest.mark.parametrize("name", ["tdmpc2", "tdmpc"])
def test_the_seed_phase_ends_with_seed_steps_updates_at_once(name):
    from agents import make_agent

    agent = make_agent(name, OBS, ACTIONS, method_params(name, **({"model_size": 1} if name == "tdmpc2" else {}),
                                                         batch_size=8, seed_steps=30), seed=0)
    calls = []
    learn = agent.learn
    agent.learn = lambda batch: calls.append(1) or learn(batch)
    _fill(agent, 29, episode=10)
    assert agent.update() == {} and calls == []
    _fill(agent, 1, episode=10, seed=1)
    assert agent.update() and len(calls) == 30  # the step that ends the seed phase
    _fill(agent, 1, episode=10, seed=2)
    agent.update()
    assert len(calls) == 31  # then one per step


@pytest.mark.parametrize("shared_start", [False, True])
@pytest.mark.parametrize("name", ["tdmpc2", "tdmpc"])
def test_the_planner_values_sequences_as_a_step_by_step_rollout_does(name, shared_start):
    """The planner rolls out the latents first and rewards the steps in two calls; the values must
    be those of the plain loop (reward, then next, step by step), on fixed inputs. ``shared_start``:
    the search's one starting latent for every sequence, whose first layers multiply it once."""
    from agents import make_agent

    agent = make_agent(name, OBS, ACTIONS, method_params(name, model_size=1), seed=0)
    model, planner = agent.model, agent.planner
    generator = torch.Generator().manual_seed(0)
    z = model.encode(torch.randn(1 if shared_start else 32, 43, generator=generator))
    actions = torch.rand(3, 32, 7, generator=generator) * 2 - 1
    with torch.no_grad():
        expected, latent, weight = 0.0, z.expand(32, -1), 1.0
        for t in range(3):
            expected = expected + weight * model.reward(latent, actions[t])
            latent = model.next(latent, actions[t])
            weight *= planner.discount
        torch.manual_seed(1)  # the policy's sample at the horizon's end
        expected = expected + weight * model.Q(latent, model.pi(latent)[0], planner.cfg.value_reduce)
        torch.manual_seed(1)
        value = planner.bootstrap(model, *planner.rollout(model, z, actions), horizon=3)
    assert value.shape == (32, 1)
    torch.testing.assert_close(value, expected, rtol=1e-6, atol=1e-6)


def _textbook_search(planner, model, z, mean, min_std, explore):
    """MPPI as written in TD-MPC2's paper: every iteration values all sequences, the policy prior's
    included, by a step-by-step rollout from the starting latent expanded to every row."""
    cfg, (horizon, action_dim) = planner.cfg, mean.shape
    n_pi, n = cfg.num_pi_trajs, cfg.num_samples
    actions = torch.empty(horizon, n, action_dim)
    latent = z.expand(n_pi, -1)
    for t in range(horizon):
        actions[t, :n_pi] = model.pi(latent)[0]
        latent = model.next(latent, actions[t, :n_pi])
    std = torch.full((horizon, action_dim), cfg.max_std)
    for _ in range(cfg.iterations):
        noise = planner._randn(horizon, n - n_pi, action_dim, device=z.device)
        actions[:, n_pi:] = (mean.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(-1, 1)
        value, latent, weight = 0.0, z.expand(n, -1), 1.0
        for t in range(horizon):
            value = value + weight * model.reward(latent, actions[t])
            latent = model.next(latent, actions[t])
            weight *= planner.discount
        value = (value + weight * model.Q(latent, model.pi(latent)[0], cfg.value_reduce)).nan_to_num(0).squeeze(1)
        elite_value, elites = torch.topk(value, cfg.num_elites)
        elite_actions = actions[:, elites]
        score = torch.exp(cfg.temperature * (elite_value - elite_value.max()))
        score = score / score.sum()
        new_mean = torch.einsum("e,hea->ha", score, elite_actions)
        new_std = torch.einsum("e,hea->ha", score, (elite_actions - new_mean.unsqueeze(1)) ** 2).sqrt()
        mean = cfg.momentum * mean + (1 - cfg.momentum) * new_mean
        std = torch.maximum(new_std, min_std).clamp(max=cfg.max_std)
    action = elite_actions[0, torch.multinomial(score, 1, generator=planner.generator)[0]]
    if explore:
        action = (action + std[0] * planner._randn(action_dim, device=z.device)).clamp(-1, 1)
    return mean, action


@pytest.mark.parametrize("name, sizes", [("tdmpc2", dict(num_q=5)), ("tdmpc", {})])
def test_the_search_plans_as_textbook_mppi_does_though_it_rolls_the_prior_out_once(name, sizes):
    """The policy prior's sequences are rolled out once per plan, not once per iteration; with the
    same random draws (the policy's samples and, of five Qs, the two members) every iteration values
    all 512 sequences as the textbook loop does, and the search ends at its mean and action, from a
    cold and from a warm start."""
    from agents import make_agent
    from platform.bench.official_tdmpc2_harness import trace_after

    tiny = dict(model_size=1, enc_dim=32, mlp_dim=64, latent_dim=16, **sizes)
    agent = make_agent(name, OBS, ACTIONS, method_params(name, **tiny), seed=0)
    planner, marker = agent.planner, "elite_value, elites = torch.topk(value"
    with torch.no_grad():
        for p in agent.model.parameters():  # rewards and Qs away from their zero initial heads
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
        z = agent.model.encode(torch.randn(1, 43, generator=torch.Generator().manual_seed(0)))
        for mean in (torch.zeros(planner.cfg.horizon, 7), torch.rand(planner.cfg.horizon, 7) - 0.5):
            results, values = [], []
            for search, function in ((planner.search, MPPI.search),
                                     (lambda *args: _textbook_search(planner, *args), _textbook_search)):
                torch.manual_seed(1)
                with trace_after(function, marker, ("value",), []) as record:
                    results.append(search(agent.model, z, mean, torch.tensor(planner.cfg.min_std), True))
                values.append(torch.stack([r["value"] for r in record]))
            assert values[0].shape == (planner.cfg.iterations, planner.cfg.num_samples)
            assert values[0].std(1).min() > 1e-3  # the sequences' values differ: there is something to match
            torch.testing.assert_close(values[0], values[1], rtol=1e-5, atol=1e-5)
            (ours_mean, ours_action), (textbook_mean, textbook_action) = results
            torch.testing.assert_close(ours_mean, textbook_mean, rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(ours_action, textbook_action, rtol=1e-5, atol=1e-5)


def test_the_kernels_operators_pass_torch_librarys_checks():
    """The operators compiled graphs call (fused.py): their schemas, fake (shape-only) versions and
    autograd registrations agree with what the kernels do, as torch.library.opcheck tests them."""
    torch.manual_seed(0)
    x, lbias, gain, bias = torch.randn(6, 16), torch.randn(16), torch.rand(16) + 0.5, torch.randn(16)
    grad = [t.clone().requires_grad_() for t in (x, lbias, gain, bias)]
    _, mean, rstd = torch.ops.cgthwm.layer_norm_mish(x, lbias, gain, bias, None)
    cases = [(torch.ops.cgthwm.layer_norm_mish.default, (*grad, None)),
             (torch.ops.cgthwm.layer_norm_simnorm.default, (*grad, 8)),
             (torch.ops.cgthwm.layer_norm_backward.default,
              (x, lbias, None, gain, bias, mean, rstd, None, torch.randn(6, 16), 0)),
             (torch.ops.cgthwm.layer_norm_mish_inference.default, (x, lbias, gain, bias, None)),
             (torch.ops.cgthwm.layer_norm_simnorm_inference.default, (x, lbias, gain, bias, 8)),
             (torch.ops.cgthwm.two_hot_decode_inference.default, (torch.randn(6, 101), -10.0, 0.2))]
    for op, args in cases:
        torch.library.opcheck(op, args)
