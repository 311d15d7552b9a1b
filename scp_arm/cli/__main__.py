"""``python -m scp_arm.cli``: the console script."""

from . import run

run()
