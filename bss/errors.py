"""Error classes that modules which must not import each other share, in a module that imports nothing:
stages/cli.py turns them into one line in every stage (`tabulate` too, which must not import torch for it),
and bss.config and bss.params_yaml both raise ConfigError.

Each is also importable where it is raised (bss.config, bss.train.loop).
"""


class ConfigError(ValueError):
    """A params file that cannot be used; the message names the file and the key."""


class NonFiniteLossError(RuntimeError):
    """A loss term became NaN or infinite; the message names the term, the step and the kept checkpoint."""
