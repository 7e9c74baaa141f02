"""The Python examples of the README and of docs/python.md run as written."""

import re

import pytest


@pytest.mark.parametrize("page", ["README.md", "docs/python.md"])
def test_the_python_examples_run(root, monkeypatch, page):
    text = (root / page).read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, f"{page} has a Python example"
    monkeypatch.chdir(root)
    for block in blocks:
        exec(compile(block, page, "exec"), {})
