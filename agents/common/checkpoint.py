"""Whole-agent checkpoints: networks, optimizers, replay buffer and RNG states, one file."""
from __future__ import annotations

import os
from pathlib import Path


class CheckpointError(RuntimeError):
    pass


def save_checkpoint(agent, path: Path, extra: dict | None = None) -> None:
    """Writes atomically: a crash mid-write leaves the previous checkpoint intact. ``extra``: the
    caller's own state (the loop's step), returned by load_checkpoint."""
    import torch  # here, not at import: the preflight's check_readable runs without loading torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(path.suffix + ".partial")
    torch.save({"format": 1, "agent": type(agent).__name__, "state": agent.state_dict(), "extra": extra or {}},
               partial)
    os.replace(partial, path)


def check_readable(path: Path) -> None:
    """Cheap check before any work starts: the file exists and is a torch zip archive."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist; check the path or start without resume")
    with open(path, "rb") as f:
        if f.read(4) != b"PK\x03\x04":
            raise CheckpointError(f"{path} is not a readable checkpoint (not a torch archive); "
                                  "delete it or resume from another file")


def load_checkpoint(agent, path: Path, check_extra=None) -> dict:
    """Restores ``agent`` in place; returns the ``extra`` saved with it. ``check_extra(extra)``
    may raise CheckpointError before anything is restored."""
    import torch

    path = Path(path)
    check_readable(path)
    try:
        # On the CPU: load_state_dict moves tensors to the modules; RNG states must stay CPU tensors.
        saved = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises many types for damaged files
        raise CheckpointError(f"{path} is not a readable checkpoint ({type(error).__name__}); "
                              "delete it or resume from another file") from None
    if not isinstance(saved, dict) or saved.get("agent") != type(agent).__name__:
        found = saved.get("agent") if isinstance(saved, dict) else type(saved).__name__
        raise CheckpointError(f"{path} holds a {found} checkpoint, not {type(agent).__name__}; "
                              "resume with the method that wrote it")
    if check_extra is not None:
        check_extra(saved.get("extra", {}))
    agent.load_state_dict(saved["state"])
    return saved.get("extra", {})
