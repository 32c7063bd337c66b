"""The code blocks of docs/agents.md and docs/social.md that claim to run, run (with a smaller
training budget)."""

import re
import textwrap
from pathlib import Path

AGENTS_MD = Path(__file__).resolve().parents[2] / "docs" / "agents.md"


def _block_after(heading: str) -> str:
    text = AGENTS_MD.read_text()
    section = text[text.index(heading) :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_sarl_in_three_lines_runs():
    code = _block_after("## SARL in three lines")
    budget = 'SARL("SarlPolicy", env, seed=0).learn(300_000)'
    assert budget in code
    code = code.replace(
        budget, 'SARL("SarlPolicy", env, seed=0, il_episodes=1, il_epochs=1).learn(8)'
    )
    namespace: dict = {}
    exec(compile(code, str(AGENTS_MD), "exec"), namespace)
    assert namespace["env"].action_space.contains(int(namespace["action"]))


SOCIAL_MD = AGENTS_MD.parent / "social.md"


def _blocks_after(path: Path, heading: str, count: int) -> list[str]:
    """The first ``count`` python blocks after ``heading`` (indented ones dedented)."""
    text = path.read_text()
    section = text[text.index(heading) :]
    blocks = re.findall(r"^( *)```python\n(.*?)^\1```", section, re.S | re.M)[:count]
    assert len(blocks) == count, f"{path.name}: {len(blocks)} python blocks after {heading!r}"
    return [textwrap.dedent(code) for _, code in blocks]


def test_pretrained_and_action_value_blocks_run():
    """'Or without training' (sarl-obs without env, sarl bound to env, another env per call)
    and the wrapper's action_values block, in the namespace of the first block."""
    first, pretrained = _blocks_after(AGENTS_MD, "## SARL in three lines", 2)
    first = first.replace(
        'SARL("SarlPolicy", env, seed=0).learn(300_000)',
        'SARL("SarlPolicy", env, seed=0, il_episodes=1, il_epochs=1).learn(8)',
    )
    (action_values,) = _blocks_after(AGENTS_MD, "* `model.policy.action_values(", 1)
    namespace: dict = {}
    for code in (first, pretrained, action_values):
        exec(compile(code, str(AGENTS_MD), "exec"), namespace)
    assert namespace["other_env"].unwrapped.config.num_humans == 10
    assert namespace["actions"].shape == (80,) and namespace["q"].shape == (80,)
    assert namespace["env"].action_space.contains(int(namespace["action"]))


def test_social_module_blocks_run():
    """The social module's first example (S scores three candidate tracklets) and the
    SOCSARL-OL 'Use' block (the privileged base bound to the env) run."""
    (score,) = _blocks_after(SOCIAL_MD, "# The social module S", 1)
    (use,) = _blocks_after(SOCIAL_MD, "### Use", 1)
    namespace: dict = {}
    exec(compile(score, str(SOCIAL_MD), "exec"), namespace)
    social = namespace["social"]
    assert social.shape == (3,) and ((social >= 0) & (social <= 1)).all()
    exec(compile(use, str(SOCIAL_MD), "exec"), namespace)
    assert namespace["env"].action_space.contains(int(namespace["action"]))
