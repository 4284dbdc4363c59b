"""``python -m platform.report``: see platform/report/build.py."""
from platform.report.build import main

main()
