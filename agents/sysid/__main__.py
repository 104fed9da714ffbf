"""``python -m agents.sysid``: the command of ``agents.sysid.cli``."""

from agents.sysid.cli import main

if __name__ == "__main__":
    main()
