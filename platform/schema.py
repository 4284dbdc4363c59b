"""The schema of one composed job: every group's values (type, range or choices) and the rules
between them, validated before any job starts (the preflight) and again at the top of each job.

Each group of ``conf/`` has a model here (the methods' are in ``agents/params.py``, beside the
agents); ``Job`` puts them together with the cross-field rules. ``validate(cfg, choices)`` turns
the first violation into one line that names the key, the value, what is allowed and the file in
``conf/`` that defines the key. A new group gets a model here and a field in ``Job``.
"""
from __future__ import annotations

from typing import Annotated, Literal, Union

from omegaconf import OmegaConf
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, model_validator

from agents import AGENTS
from agents.params import Demos as DemoLearning, Fraction, NonNegative, NonNegativeInt, PARAMS, Positive, PositiveInt, backbones, fields
from platform.config import CONF_DIR, group_options, method_lineage, plain
from platform.curriculum import BUCKETS, Curriculum as CurriculumLogic, CURRICULUM_ENVS, curriculum_enabled

GROUPS = ("method", "env", "curriculum", "ablation", "budget", "tracking", "experiment")
LOCAL_LAUNCHERS = ("local", "parallel")  # jobs run on this machine: its devices are theirs


class SchemaError(ValueError):
    """A config value the schema refuses; the message is one line."""


class Group(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Haptics(Group):
    """Absent keys: the toy envs' haptics, which have no simulator behind them."""
    enabled: bool
    zeroed: bool
    window: PositiveInt
    source: Literal["observer", "ft_sensor"] | None = None
    observer_method: Literal["momentum", "direct"] | None = None
    observer_gain: Positive | None = None
    frame: Literal["tcp", "base"] | None = None
    force_noise_std: NonNegative | None = None
    torque_noise_std: NonNegative | None = None
    bias: Annotated[list[float], Field(min_length=6, max_length=6)] | None = None
    lowpass_hz: Positive | None = None


class ComplexPegHoleKwargs(Group):
    dataset: str | None
    dataset_size: PositiveInt
    dataset_seed: NonNegativeInt
    tier: Literal[BUCKETS] | None
    object_ids: Annotated[list[NonNegativeInt], Field(min_length=1)] | None


class ComplexPegInsertionKwargs(ComplexPegHoleKwargs):
    standoff: Positive
    max_offset: NonNegative
    max_tilt_deg: NonNegative
    max_roll_deg: NonNegative
    pos_scale: Positive
    rot_scale: Positive
    max_lead: Positive
    max_lead_rad: Positive
    success_bonus: NonNegative
    tool_frame: Literal["peg_head", "tcp"]


# envs whose task_kwargs have a schema; both hold ComplexPeg-Hole objects (annotations, tiers)
TASK_KWARGS = {"ComplexPegHole-v1": ComplexPegHoleKwargs, "ComplexPegInsertion-v1": ComplexPegInsertionKwargs}


class Env(Group):
    """ManiSkill keys are absent on the built-in toy envs (PointMass)."""
    name: str
    id: str
    max_episode_steps: PositiveInt
    eval_seed: NonNegativeInt
    num_stages: PositiveInt | None = None  # task stages in info["stage"] before success; None: none
    obs_mode: Literal["state"] | None = None
    control_mode: Literal["pd_ee_delta_pose", "pd_ee_delta_pos", "pd_ee_pose", "pd_joint_delta_pos",
                          "pd_joint_pos", "pd_joint_vel", "pd_ee_target_delta_pose",
                          "pd_ee_target_delta_pos", "pd_joint_target_delta_pos"] | None = None
    reward_mode: Literal["dense", "normalized_dense", "sparse"] | None = None
    sim_freq: PositiveInt | None = None
    control_freq: PositiveInt | None = None
    sim_backend: Literal["physx_cpu", "physx_cuda"] | None = None
    render_backend: Literal["auto", "cpu", "gpu"] | None = None
    task_kwargs: dict = {}
    annotations_in_obs: bool = False
    finger_coupling: Literal["tendon", "drives"] | None = None
    haptics: Haptics | None = None

    @model_validator(mode="after")
    def _consistent(self):
        if self.sim_freq and self.control_freq and self.sim_freq % self.control_freq:
            raise ValueError(f"env.sim_freq ({self.sim_freq}) must be a multiple of env.control_freq "
                             f"({self.control_freq}): each action spans whole physics steps")
        h = self.haptics
        if h and h.lowpass_hz and self.sim_freq and h.lowpass_hz >= self.sim_freq / 2:
            raise ValueError(f"env.haptics.lowpass_hz ({h.lowpass_hz}) must be below half of env.sim_freq "
                             f"({self.sim_freq / 2:g} Hz), the haptic sampling rate")
        if h and h.observer_gain and self.sim_freq and h.observer_gain > self.sim_freq:
            raise ValueError(f"env.haptics.observer_gain ({h.observer_gain:g}/s) must not exceed env.sim_freq "
                             f"({self.sim_freq}): the discrete observer is stable for K dt <= 1")
        if h and h.source == "observer" and self.sim_backend == "physx_cuda":
            raise ValueError("env.haptics.source=observer needs the CPU pinocchio model; with "
                             "env.sim_backend=physx_cuda use env.haptics.source=ft_sensor")
        if self.finger_coupling == "drives" and self.id not in CURRICULUM_ENVS:
            raise ValueError(f"env.finger_coupling=drives exists on the peg tasks ({', '.join(CURRICULUM_ENVS)}), "
                             f"not on {self.id}; set env.finger_coupling=tendon")
        if self.annotations_in_obs and self.id not in TASK_KWARGS:
            raise ValueError(f"env.annotations_in_obs=true needs ComplexPeg-Hole objects ({', '.join(TASK_KWARGS)}), "
                             f"not {self.id}")
        if self.id in TASK_KWARGS:
            try:
                TASK_KWARGS[self.id].model_validate(self.task_kwargs)
            except ValidationError as error:
                first = error.errors()[0]
                key = ".".join(["env.task_kwargs", *map(str, first["loc"])])
                raise ValueError(f"{key}={first.get('input')!r}: {first['msg']}") from None
        return self


class Pool(Group):
    threshold: Fraction
    attempts: PositiveInt
    probability: Fraction
    capacity: PositiveInt


class Curriculum(Group):
    """Shapes and sums (one row per stage, ...) are platform/curriculum.py's own check."""
    enabled: bool | None
    stage_weights: list[list[Fraction]]
    perturbation_intervals: list[list[Fraction]]
    configurations_per_bucket: PositiveInt
    recurring_share: Fraction
    episodes_per_evaluation: PositiveInt
    window: PositiveInt
    m_of_k: PositiveInt
    thresholds: list[Fraction]
    dwell_steps: NonNegativeInt
    smoothing_steps: NonNegativeInt
    replay_mix: list[list[Fraction]]
    pool: Pool


class Ablation(Group):
    name: str
    label: Annotated[str, Field(min_length=1)]  # its name in figures and tables


class Claim(Group):
    """A comparison the report states with its statistics: ``better`` against ``worse``, each a row of
    the experiment written method/ablation (cgthwm/none)."""
    name: Annotated[str, Field(min_length=1)]
    better: Annotated[str, Field(pattern=r"^[a-z0-9_]+/[a-z0-9_]+$")]
    worse: Annotated[str, Field(pattern=r"^[a-z0-9_]+/[a-z0-9_]+$")]


class Experiment(Group):
    """A paper experiment (conf/experiment/): its jobs are methods x ablations x seeds."""
    name: Annotated[str, Field(min_length=1)]
    figure: str
    title: str
    methods: Annotated[list[Literal[AGENTS]], Field(min_length=1)]
    ablations: Annotated[list[str], Field(min_length=1)]
    ablations_of: dict[str, Annotated[list[str], Field(min_length=1)]] = {}  # per method, instead of ablations
    seeds: PositiveInt
    claims: list[Claim] = []

    @model_validator(mode="after")
    def _consistent(self):
        known = group_options("ablation")
        strays = [m for m in self.ablations_of if m not in self.methods]
        if strays:
            raise ValueError(f"experiment.ablations_of: {', '.join(strays)} not in experiment.methods")
        unknown = [a for a in [*self.ablations, *(a for v in self.ablations_of.values() for a in v)] if a not in known]
        if unknown:
            raise ValueError(f"experiment.ablations: {', '.join(unknown)} not in conf/ablation/ "
                             f"(known: {', '.join(known)})")
        pairs = {f"{m}/{a}" for m in self.methods for a in self.ablations_of.get(m, self.ablations)}
        for claim in self.claims:
            for side in (claim.better, claim.worse):
                if side not in pairs:
                    raise ValueError(f"experiment.claims: {claim.name!r} compares {side}, not a row of the "
                                     f"experiment ({', '.join(sorted(pairs))})")
        return self


class Budget(Group):
    name: str
    total_steps: PositiveInt
    eval_every: PositiveInt
    eval_episodes: PositiveInt
    video_every: NonNegativeInt
    method_overrides: dict[str, dict]
    curriculum_overrides: dict

    @model_validator(mode="after")
    def _consistent(self):
        if self.eval_every > self.total_steps:
            raise ValueError(f"budget.eval_every ({self.eval_every}) exceeds budget.total_steps "
                             f"({self.total_steps}): no evaluation but the last")
        for method, values in self.method_overrides.items():
            if method not in PARAMS:
                raise ValueError(f"budget.method_overrides.{method}: unknown method; known: {', '.join(PARAMS)}")
            unknown = set(values) - fields(method)
            if unknown:
                raise ValueError(f"budget.method_overrides.{method}: {', '.join(sorted(unknown))} "
                                 f"not a {method} parameter")
        unknown = set(self.curriculum_overrides) - set(Curriculum.model_fields)
        if unknown:
            raise ValueError(f"budget.curriculum_overrides: {', '.join(sorted(unknown))} not a curriculum key")
        return self


class Tracking(Group):
    uri: str | None
    experiment: Annotated[str, Field(min_length=1)]
    flush_every_s: NonNegative
    progress_every_s: Positive
    log_checkpoints: bool
    system_metrics_every_s: NonNegative
    multirun_key: str | None


class Demos(Group):
    path: Annotated[str, Field(min_length=1)]
    count: PositiveInt


class Trial(Group):
    study: str | None
    storage: str | None
    number: NonNegativeInt | None
    objective: Annotated[str, Field(pattern=r"^eval/")]
    parent_run: str | None


class Checkpoint(Group):
    every: NonNegativeInt
    path: str
    resume: str | None


class Launch(Group):
    max_parallel: PositiveInt | None
    max_jobs: PositiveInt


class Launcher(BaseModel):
    """The values our launcher files set (submitit's dataclasses already check their types)."""
    model_config = ConfigDict(extra="allow", strict=True)
    timeout_min: PositiveInt


class SlurmLauncher(Launcher):
    cpus_per_task: PositiveInt
    gpus_per_node: NonNegativeInt | None
    tasks_per_node: PositiveInt
    mem_gb: Positive | None
    signal_delay_s: NonNegativeInt
    max_num_timeout: NonNegativeInt
    array_parallelism: PositiveInt


LAUNCHERS = {"local": None, "parallel": Launcher, "slurm": SlurmLauncher}

Method = Annotated[Union[tuple(PARAMS.values())], Field(discriminator="name")]


class Job(Group):
    method: Method
    env: Env
    curriculum: Curriculum
    ablation: Ablation
    budget: Budget
    tracking: Tracking
    seed: NonNegativeInt
    device: Annotated[str, Field(pattern=r"^(auto|cpu|cuda(:\d+)?)$")]
    torch_threads: PositiveInt | None
    fused_kernels: Literal["auto", "on", "off"]
    resume: Literal["auto", "never"]
    demos: Demos
    checkpoint: Checkpoint
    trial: Trial
    launch: Launch
    experiment: Experiment | None = None  # only with +experiment=NAME

    @model_validator(mode="after")
    def _consistent(self, info: ValidationInfo):
        cfg = OmegaConf.create({"method": {"name": self.method.name}, "env": {"id": self.env.id},
                                "curriculum": self.curriculum.model_dump()})
        if curriculum_enabled(cfg):
            if self.env.id not in CURRICULUM_ENVS:
                raise ValueError(f"the curriculum needs {' or '.join(CURRICULUM_ENVS)}, not {self.env.id}; "
                                 "set curriculum.enabled=false or pick env=complex_peg_hole")
            CurriculumLogic(cfg.curriculum, seed=0)  # its stage shapes and sums
        if isinstance(self.method, DemoLearning) and self.method.bc_selection == "return":
            self._check_clone_scoring()
        launcher = (info.context or {}).get("launcher")
        if self.device.startswith("cuda") and launcher in LOCAL_LAUNCHERS:
            import torch

            if not torch.cuda.is_available():
                raise ValueError(f"device={self.device} but this machine has no CUDA device; use device=auto "
                                 "(the GPU where a job has one) or device=cpu")
        return self


    def _check_clone_scoring(self) -> None:
        """Scoring clones by their return spends env steps of the budget (platform/loop.py's pretrain)."""
        method, episode = self.method, self.env.max_episode_steps
        iterations = method.bc_iterations if method.bc_iterations is not None else 2 * method.demo_count * episode
        checks = -(-iterations // method.bc_selection_every)
        spent = checks * method.bc_selection_episodes * episode
        if spent >= self.budget.total_steps:
            raise ValueError(f"method.bc_selection=return scores {checks} clones on {method.bc_selection_episodes} "
                             f"episodes each: {spent} env steps, not less than budget.total_steps="
                             f"{self.budget.total_steps}; raise method.bc_selection_every, lower "
                             "method.bc_selection_episodes or set method.bc_selection=held_out")


def _option_files(group: str, option: str, choices: dict) -> list[str]:
    """A group option's file and the files it builds on (its defaults list), its own first."""
    if group == "method":
        backbone = next((v for k, v in choices.items() if k.startswith("method/backbone")), None)
        return method_lineage(option, backbone)[::-1]
    files = [option]
    while (CONF_DIR / group / f"{files[-1]}.yaml").is_file():
        defaults = OmegaConf.to_container(OmegaConf.load(CONF_DIR / group / f"{files[-1]}.yaml")).get("defaults", [])
        bases = [d for d in defaults if isinstance(d, str) and d != "_self_"]
        if not bases:
            break
        files.append(bases[0])
    return files


def defining_file(key: str, choices: dict) -> str:
    """The file in conf/ that defines ``key`` (dotted), following a group option's defaults list."""
    parts = key.split(".")
    if parts[0] == "hydra" and parts[1:2] == ["launcher"]:
        return f"conf/hydra/launcher/{choices.get('hydra/launcher')}.yaml"
    if parts[0] not in GROUPS or choices.get(parts[0]) is None:
        return "conf/config.yaml"
    group, option = parts[0], choices[parts[0]]
    for name in _option_files(group, option, choices):
        path = CONF_DIR / group / f"{name}.yaml"
        if not path.is_file():
            return f"conf/{group}/"
        inner = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
        for part in parts[1:]:
            inner = inner.get(part) if isinstance(inner, dict) else None
        if inner is not None or len(parts) == 1:
            return str(path.relative_to(CONF_DIR.parent))
    return str((CONF_DIR / group / f"{option}.yaml").relative_to(CONF_DIR.parent))


def _one_line(error: ValidationError, prefix: tuple, choices: dict) -> str:
    first = error.errors()[0]
    loc = list(prefix) + [str(p) for p in first["loc"]]
    if len(loc) > 1 and loc[0] == "method" and loc[1] in PARAMS:
        method = loc.pop(1)  # the discriminators' tags (the method's name, its backbone), not keys
        if loc[1:2] and loc[1] in backbones(method):
            del loc[1]
    key = ".".join(loc)
    message = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        message = "not a key of this group"
    more = f" (and {len(error.errors()) - 1} more)" if len(error.errors()) > 1 else ""
    if first["type"] == "value_error" or not key:
        return f"{message}{more} ({defining_file(key, choices)})"
    return f"{key}={first['input']!r}: {message}{more} (defined in {defining_file(key, choices)})"


def validate_budget(budget, choices: dict) -> None:
    """The budget group alone: it must be sound before its overrides are applied."""
    try:
        Budget.model_validate(plain(budget))
    except ValidationError as error:
        raise SchemaError(_one_line(error, ("budget",), choices)) from None


def validate_experiment(experiment, choices: dict) -> None:
    """The experiment group alone: its matrix must be sound before its jobs are derived from it."""
    try:
        Experiment.model_validate(plain(experiment))
    except ValidationError as error:
        raise SchemaError(_one_line(error, ("experiment",), choices)) from None


def validate(cfg, choices: dict, launcher_cfg=None) -> None:
    """Raises SchemaError (one line) unless the job config ``cfg`` (budget applied, no ``hydra``
    node) and the launcher's values (plain, as ``config.compose_job`` gives them) satisfy the schema."""
    launcher = choices.get("hydra/launcher")
    method, backbone = cfg.method.get("name"), cfg.method.get("backbone")
    if method in PARAMS and backbone is not None and backbone not in backbones(method):
        raise SchemaError(f"method.backbone={backbone}: {method} builds on {' or '.join(backbones(method))}; "
                          "drop method.backbone or pick one of them")
    try:
        Job.model_validate(plain(cfg), context={"launcher": launcher})
    except ValidationError as error:  # the rules' ValueErrors arrive wrapped in it too
        raise SchemaError(_one_line(error, (), choices)) from None
    model = LAUNCHERS.get(launcher)
    if model is not None and launcher_cfg is not None:
        try:
            model.model_validate(launcher_cfg)
        except ValidationError as error:
            raise SchemaError(_one_line(error, ("hydra", "launcher"), choices)) from None
