"""Imports flow one way: so3 -> encoders/denoisers -> policies -> train/evaluate -> cli; envs and data stand apart."""

import ast
import pathlib

import pytest

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "sdp"

# package -> packages of sdp it must never import
FORBIDDEN = {
    "so3": {"encoders", "denoisers", "policies", "train", "evaluate", "cli", "envs", "data", "bench"},
    "encoders": {"denoisers", "policies", "train", "evaluate", "cli", "envs"},
    "denoisers": {"encoders", "policies", "train", "evaluate", "cli", "envs"},
    "policies": {"train", "evaluate", "cli", "envs"},
    "envs": {"so3", "encoders", "denoisers", "policies", "train", "evaluate", "cli"},
    "data": {"encoders", "denoisers", "policies", "train", "evaluate", "cli", "envs"},
}


def _sdp_imports(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("sdp."):
                    found.add(a.name.split(".")[1])
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.startswith("sdp."):
            found.add(node.module.split(".")[1])
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_imports_flow_one_way(package):
    root = SRC / package
    if not root.exists():
        pytest.skip(f"sdp.{package} not written yet")
    bad = []
    for f in root.rglob("*.py"):
        wrong = _sdp_imports(f) & FORBIDDEN[package]
        if wrong:
            bad.append(f"{f.relative_to(SRC)} imports {sorted(wrong)}")
    assert not bad, "\n".join(bad)


def test_package_imports_without_heavy_modules():
    import subprocess
    import sys

    code = "import sys, sdp, sdp.cli; sdp.cli.build_parser(); print(sorted(m for m in ('mujoco','diffusers','h5py') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", f"`sdp --help` imports heavy modules: {out}"
