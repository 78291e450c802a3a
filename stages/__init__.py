"""The stage scripts of dvc.yaml, one per stage kind (`python -m stages.<name>`): read args / call bss / write.

Every stage process comes through here first, so that the CPU pins of params' `reproducible` are set before
any stage loads torch (bss.cpu_pins), and so that a torchrun worker dies with its launcher from its first
moment (bss.launcher).
"""
from bss.cpu_pins import pin_before_torch
from bss.launcher import die_with_launcher

die_with_launcher()
pin_before_torch()
