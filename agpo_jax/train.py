"""`python -m agpo_jax.train [flags]`: the command line, in agpo_jax/cli.py.

The package's `agpo_jax.train(config)` is the Python API (agpo_jax/api.py); this module
exists so that the documented command keeps its name."""

from agpo_jax.cli import main

if __name__ == "__main__":
    main()
