"""A run's checkpoint: the agent (networks, optimizers, replay, RNG states), the step, whether that
step's evaluation is still due, and the curriculum's state. A reopened run continues from its own
checkpoint and keeps writing there; ``checkpoint.resume`` starts a new run from another run's."""
from __future__ import annotations

from agents.common.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from platform.launch import Stopped


class Checkpoints:
    def __init__(self, cfg, run, agent, curriculum):
        self.run, self.agent, self.curriculum = run, agent, curriculum
        self.resume_from = run.checkpoint or cfg.checkpoint.resume
        self.path = run.checkpoint or cfg.checkpoint.path
        self.every, self.total_steps = cfg.checkpoint.every, cfg.budget.total_steps
        self.log_artifact = cfg.tracking.log_checkpoints  # large: only when asked; the artifact is the latest

    def restore(self) -> tuple[int, bool]:
        """(the first step to run, whether the evaluation of the step before it is due): from the
        checkpoint to resume from, or (1, False) without one."""
        if not self.resume_from:
            return 1, False
        with_curriculum = self.curriculum is not None

        def same_curriculum(extra: dict) -> None:
            written_with = extra.get("curriculum") is not None
            if written_with != with_curriculum:
                raise CheckpointError(f"{self.resume_from} was written {'with' if written_with else 'without'} "
                                      f"the curriculum; resume with curriculum.enabled={str(written_with).lower()}")

        extra = load_checkpoint(self.agent, self.resume_from, same_curriculum)
        if with_curriculum:
            self.curriculum.load_state_dict(extra["curriculum"])
        return extra["step"] + 1, extra.get("eval_due", False)

    def due(self, step: int) -> bool:
        return step == self.total_steps or bool(self.every and step % self.every == 0)

    def save(self, step: int, eval_due: bool = False) -> None:
        """``eval_due``: the evaluation of ``step`` was interrupted; the resumed job runs it first."""
        save_checkpoint(self.agent, self.path, {
            "step": step, "eval_due": eval_due,
            "curriculum": None if self.curriculum is None else self.curriculum.state_dict()})
        self.run.set_tags({"checkpoint": self.path, "checkpoint_step": step})
        if self.log_artifact:
            self.run.log_file(self.path, "checkpoint")

    def stop_here(self, signum: int, step: int, eval_due: bool = False) -> Stopped:
        """Saves and flushes; the caller raises what this returns."""
        self.save(step, eval_due)
        self.run.flush()
        return Stopped(signum, step)
