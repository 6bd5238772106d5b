"""CLI subcommands, one module each; ``survive_py.cli`` registers them."""
