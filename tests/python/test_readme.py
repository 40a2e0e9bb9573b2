"""The training step of the top README's "From Python" section runs as printed."""
import os
import re

import torch

HERE = os.path.dirname(os.path.abspath(__file__))


def test_readme_training_step(capsys):
    with open(os.path.join(HERE, "..", "..", "README.md"), encoding="utf-8") as f:
        text = f.read()
    section = text[text.index("## From Python"):]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    model = namespace["model"]
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters())
    assert torch.isfinite(namespace["total"]) and "kl of the finest scale" in capsys.readouterr().out
