"""Makes ``platform`` the project package even if pytest imported the standard library's first."""
import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
if not str(getattr(sys.modules.get("platform"), "__file__", "")).startswith(str(ROOT)):
    sys.modules.pop("platform", None)
    sys.path.insert(0, str(ROOT))
    importlib.import_module("platform")
