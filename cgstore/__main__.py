"""``python -m cgstore``: the command line."""

from cgstore.tools.cli import run

if __name__ == "__main__":
    run()
