"""``python -m agents.nn_mpc``: the command of ``agents.nn_mpc.cli``."""

import sys

from agents.nn_mpc.cli import main

if __name__ == "__main__":
    sys.exit(main())
