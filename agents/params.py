"""Every agent's hyperparameters as a schema: type, range or choices, and the rules between them.

``conf/method/<name>.yaml`` holds the values (one comment each); this holds what a value may be.
The preflight validates each job's method against ``PARAMS[name]`` (platform/schema.py), so a bad
value stops before any job starts. ``PARAMS`` is also the list of methods (``agents.AGENTS``).
"""
from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

PositiveInt = Annotated[int, Field(ge=1)]
NonNegativeInt = Annotated[int, Field(ge=0)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Fraction = Annotated[float, Field(ge=0, le=1)]
Discount = Annotated[float, Field(gt=0, le=1)]
Hidden = Annotated[list[PositiveInt], Field(min_length=1)]


class Params(BaseModel):
    """Strict: an int where an int belongs (not "3", not true), no keys beyond the schema's."""
    model_config = ConfigDict(extra="forbid", strict=True)


class TDMPC2(Params):
    name: Literal["tdmpc2"]
    model_size: Literal[1, 5, 19, 48, 317]
    enc_dim: PositiveInt | None
    mlp_dim: PositiveInt | None
    latent_dim: PositiveInt | None
    num_enc_layers: PositiveInt | None
    num_q: Annotated[int, Field(ge=2)] | None  # planning and TD targets sample two members
    simnorm_dim: PositiveInt
    dropout: Annotated[float, Field(ge=0, lt=1)]
    num_bins: Annotated[int, Field(ge=2)]
    vmin: float
    vmax: float
    log_std_min: float
    log_std_max: float
    consistency_coef: NonNegative
    reward_coef: NonNegative
    value_coef: NonNegative
    rho: Discount
    entropy_coef: NonNegative
    tau: Discount
    discount: Discount | None
    discount_min: Discount
    discount_max: Discount
    episode_length: PositiveInt
    horizon: PositiveInt
    iterations: PositiveInt
    num_samples: PositiveInt
    num_pi_trajs: NonNegativeInt
    num_elites: PositiveInt
    temperature: Positive
    min_std: Positive
    max_std: Positive
    batch_size: PositiveInt
    lr: Positive
    enc_lr_scale: Positive
    grad_clip_norm: Positive
    buffer_size: PositiveInt
    seed_steps: NonNegativeInt | None
    update_ratio: Annotated[float, Field(gt=0, le=64)]
    compile: bool

    @model_validator(mode="after")
    def _consistent(self):
        if self.num_pi_trajs >= self.num_samples:
            raise ValueError(f"num_pi_trajs ({self.num_pi_trajs}) must be below num_samples ({self.num_samples})")
        if self.num_elites > self.num_samples:
            raise ValueError(f"num_elites ({self.num_elites}) cannot exceed num_samples ({self.num_samples})")
        for low, high in (("vmin", "vmax"), ("log_std_min", "log_std_max"), ("min_std", "max_std"),
                          ("discount_min", "discount_max")):
            if getattr(self, low) > getattr(self, high):
                raise ValueError(f"{low} ({getattr(self, low)}) must not exceed {high} ({getattr(self, high)})")
        if self.latent_dim is not None and self.latent_dim % self.simnorm_dim:
            raise ValueError(f"latent_dim ({self.latent_dim}) must be a multiple of simnorm_dim ({self.simnorm_dim})")
        return self


class CGTHWM(TDMPC2):
    name: Literal["cgthwm"]
    haptic_dim: PositiveInt


class TDMPC(Params):
    name: Literal["tdmpc"]
    latent_dim: PositiveInt
    mlp_dim: PositiveInt
    enc_dim: PositiveInt
    consistency_coef: NonNegative
    reward_coef: NonNegative
    value_coef: NonNegative
    rho: Discount
    tau: Discount
    update_freq: PositiveInt
    discount: Discount
    horizon: PositiveInt
    horizon_schedule_steps: NonNegativeInt
    iterations: PositiveInt
    num_samples: PositiveInt
    mixture_coef: Annotated[float, Field(ge=0, lt=1)]
    num_elites: PositiveInt
    temperature: Positive
    momentum: Annotated[float, Field(ge=0, lt=1)]
    max_std: Positive
    std_schedule: Annotated[list[Positive], Field(min_length=3, max_length=3)]  # from, to, over env steps
    batch_size: PositiveInt
    lr: Positive
    grad_clip_norm: Positive
    buffer_size: PositiveInt
    per_alpha: NonNegative
    per_beta: NonNegative
    seed_steps: NonNegativeInt
    update_ratio: Annotated[float, Field(gt=0, le=64)]

    @model_validator(mode="after")
    def _consistent(self):
        if self.num_elites > self.num_samples:
            raise ValueError(f"num_elites ({self.num_elites}) cannot exceed num_samples ({self.num_samples})")
        if self.std_schedule[2] != int(self.std_schedule[2]):
            raise ValueError(f"std_schedule's third value ({self.std_schedule[2]}) is a number of env steps")
        return self


class SAC(Params):
    name: Literal["sac"]
    learning_rate: Positive
    buffer_size: PositiveInt
    learning_starts: NonNegativeInt
    batch_size: PositiveInt
    gamma: Discount
    tau: Discount
    ent_coef: Annotated[str, Field(pattern=r"^auto(_\d+(\.\d*)?(e-?\d+)?)?$")] | Positive  # auto, auto_0.1, 0.2
    gradient_steps: PositiveInt
    net_arch: Hidden
    normalize_obs: bool


class PPO(Params):
    name: Literal["ppo"]
    learning_rate: Positive
    n_steps: Annotated[int, Field(ge=2)]
    batch_size: Annotated[int, Field(ge=2)]  # advantages are normalised per minibatch
    n_epochs: PositiveInt
    gamma: Discount
    gae_lambda: Fraction
    clip_range: Positive
    ent_coef: NonNegative
    vf_coef: NonNegative
    max_grad_norm: Positive
    net_arch: Hidden
    normalize_obs: bool

    @model_validator(mode="after")
    def _consistent(self):
        if self.batch_size > self.n_steps:
            raise ValueError(f"batch_size ({self.batch_size}) cannot exceed n_steps ({self.n_steps}), "
                             "the rollout it is drawn from")
        return self


class Demos(Params):
    """What MoDem and DEMO³ add to their world model (its schema: the backbone's)."""
    demo_path: Annotated[str, Field(min_length=1)]
    demo_count: PositiveInt
    bc_iterations: NonNegativeInt | None
    bc_lr: Positive
    bc_steps: Literal["first", "all"]
    bc_selection: Literal["none", "held_out", "return"]
    bc_selection_every: PositiveInt
    bc_selection_episodes: PositiveInt
    seed_noise: NonNegative
    demo_fraction: Annotated[list[Annotated[float, Field(ge=0)]], Field(min_length=3, max_length=3)]  # from, to, steps
    handover_steps: NonNegativeInt

    @model_validator(mode="after")
    def _demo_schedule(self):
        start, end, steps = self.demo_fraction
        if start > 1 or end > 1 or steps != int(steps):
            raise ValueError(f"demo_fraction {self.demo_fraction}: two fractions in [0, 1], then a number of env steps")
        if self.bc_selection == "held_out" and self.demo_count < 2:
            raise ValueError("bc_selection=held_out holds out one demo: it needs demo_count >= 2")
        return self


class MoDemOnTDMPC(Demos, TDMPC):
    name: Literal["modem"]
    backbone: Literal["tdmpc"]


class MoDemOnTDMPC2(Demos, TDMPC2):
    name: Literal["modem"]
    backbone: Literal["tdmpc2"]


class DEMO3(Demos, TDMPC2):
    name: Literal["demo3"]
    backbone: Literal["tdmpc2"]  # DEMO³ is defined on TD-MPC2
    num_stages: PositiveInt
    disc_dim: PositiveInt
    disc_lr: Positive
    reward_learning: Literal["discriminator", "stage_only"]


# method -> its schema; a method on several world models (MoDem) has one per backbone
VARIANTS: dict[str, tuple[type[Params], ...]] = {
    "cgthwm": (CGTHWM,), "sac": (SAC,), "ppo": (PPO,), "tdmpc2": (TDMPC2,), "tdmpc": (TDMPC,),
    "modem": (MoDemOnTDMPC, MoDemOnTDMPC2), "demo3": (DEMO3,)}
PARAMS = {name: variants[0] if len(variants) == 1 else Annotated[Union[variants], Field(discriminator="backbone")]
          for name, variants in VARIANTS.items()}


def fields(method: str) -> set[str]:
    """The parameter names method ``method`` takes, on any of its backbones."""
    return {name for variant in VARIANTS[method] for name in variant.model_fields}


def backbones(method: str) -> tuple[str, ...]:
    """The world models ``method`` builds on (``method.backbone``); () for a method without one."""
    return tuple(v.model_fields["backbone"].annotation.__args__[0] for v in VARIANTS[method]
                 if "backbone" in v.model_fields)


def learns_from_demos(method: str) -> bool:
    return issubclass(VARIANTS[method][0], Demos)
