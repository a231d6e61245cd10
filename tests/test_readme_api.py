"""The README's Python API section runs as written."""

import re

from conftest import REPO


def test_python_api_examples_run():
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 3
    namespace = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["frame"].shape == (480, 640, 3)
    assert namespace["observation"].shape == (14,) and set(namespace["info"]) >= {"crashed", "lap_complete"}
    assert namespace["env"].observation_spec["observation"].shape == (14,)
