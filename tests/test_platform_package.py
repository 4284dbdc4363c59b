"""The project's ``platform`` package shadows the standard library's; both must work."""
import subprocess
import sys

from tests.helpers import ROOT


def test_stdlib_functions_and_project_modules_in_one_process():
    code = ("import platform, sys; assert platform.system() == 'Linux'; "
            "assert platform.python_version() == '%d.%d.%d' % sys.version_info[:3]; "
            "import platform.run, platform.tracking; import numpy, torch, mlflow, sapien; "
            "print(platform.__file__)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(ROOT / "platform" / "__init__.py")


def test_pytest_process_sees_the_project_package():
    import platform

    assert platform.__file__ == str(ROOT / "platform" / "__init__.py")
    assert platform.machine() and platform.system() == "Linux"
    import platform.cli  # noqa: F401
