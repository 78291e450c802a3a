"""bss: bootstrapped self-supervised training with monocular video (Zhang & Leonard, IROS 2021)."""
