"""The README starts with the two set-up commands (the main job, the tests) and CI runs exactly its test command."""

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _first_block() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```bash\n(.*?)```", text, re.S)
    assert block and text.index("```bash") < 200, "README must open with its bash block of set-up commands"
    return [line.split("#")[0].strip() for line in block.group(1).strip().splitlines()]


def test_readme_opens_with_the_main_job_and_the_tests_and_ci_runs_the_same_tests():
    main_job, tests = _first_block()[:2]
    assert main_job.startswith("bash scripts/setup.sh && ") and "sdp quickstart" in main_job
    assert tests.startswith("bash scripts/setup.sh && ")
    test_command = tests.removeprefix("bash scripts/setup.sh && ")
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert "bash scripts/setup.sh" in ci and ci[-1] == test_command, (ci, test_command)
    script = ROOT / test_command.split()[-1]
    assert script.is_file() and "pytest" in script.read_text()
