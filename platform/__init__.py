"""Orchestration package: the only code that knows Hydra, MLflow and launchers.

Its name shadows the standard-library ``platform`` module, which numpy, torch,
sapien and mlflow import. So that both work in one process, this file first
executes the standard library's ``platform.py`` into this package's namespace:
``platform.system()`` etc. behave as usual, and ``platform.run`` etc. are the
project's submodules.
"""
import os as _os
import sysconfig as _sysconfig

_PACKAGE_DOC = __doc__
_STDLIB_PLATFORM = _os.path.join(_sysconfig.get_paths()["stdlib"], "platform.py")
with open(_STDLIB_PLATFORM, encoding="utf-8") as _f:
    exec(compile(_f.read(), _STDLIB_PLATFORM, "exec"), globals())
__doc__ = _PACKAGE_DOC  # the exec replaced it with the stdlib docstring
