"""The torch-free client distribution (``clients/python``, ``sdp-client``): its wheel holds ``sdp_client`` alone, asks
for NumPy, pyzmq and msgpack only; installed into a bare virtual environment (no torch, no MuJoCo, no ``sdp``: only
those three, linked from this environment) it drives ``sdp serve``; and ``sdp_client`` imports nothing of ``sdp``."""

import ast
import importlib.util
import pathlib
import subprocess
import sys
import venv
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
CLIENT_SRC = ROOT / "src" / "sdp_client"
DEPS = ("numpy", "zmq", "msgpack")  # import names of the three requirements

DRIVE = """
import sys
import numpy as np
from sdp_client import PolicyClient
absent = []
for name in ("torch", "mujoco", "sdp", "e3nn"):
    try:
        __import__(name)
    except ImportError:
        absent.append(name)
rng = np.random.default_rng(0)
step = {"point_cloud": rng.random((1, 64, 6), dtype=np.float32), "ee_pos": np.zeros((1, 1, 3), np.float32),
        "ee_rot": np.eye(3, dtype=np.float32)[None, None].copy(), "gripper": np.zeros((1, 1, 1), np.float32)}
with PolicyClient(port=PORT, timeout_s=60) as client:
    a = client.select_action(step)
print(a.shape, absent, sys.prefix != sys.base_prefix)
"""


def test_the_client_package_imports_nothing_of_sdp():
    bad = []
    for f in sorted(CLIENT_SRC.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
            bad += [f"{f.name}: {n}" for n in names if n.split(".")[0] in ("sdp", "torch", "mujoco")]
    assert not bad, bad
    assert (ROOT / "clients" / "python" / "src" / "sdp_client").resolve() == CLIENT_SRC.resolve()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
                    "-w", str(out), str(ROOT / "clients" / "python")], check=True, capture_output=True, timeout=300)
    (whl,) = out.glob("sdp_client-*.whl")
    return whl


def test_the_wheel_holds_the_client_alone_and_asks_for_three_packages(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    packages = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert packages == {"sdp_client"}
    assert {p.name for p in CLIENT_SRC.glob("*.py")} == {n.split("/")[1] for n in names if n.startswith("sdp_client/")}
    requires = sorted(line.split(":", 1)[1].strip().split(">")[0].split("=")[0].split("<")[0].strip()
                      for line in meta.splitlines() if line.startswith("Requires-Dist:"))
    assert requires == ["msgpack", "numpy", "pyzmq"]


def _bare_env(tmp: pathlib.Path, wheel: pathlib.Path) -> pathlib.Path:
    """A virtual environment without pip, the wheel installed into it by this environment's pip, and NumPy, pyzmq
    and msgpack (only) reachable through a ``.pth`` file of links to this environment's copies; returns its python."""
    env = tmp / "robot"
    venv.EnvBuilder(with_pip=False).create(env)
    python = env / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
                    str(wheel)], check=True, capture_output=True, timeout=300)
    linked = tmp / "deps"
    linked.mkdir()
    for name in DEPS:
        origin = pathlib.Path(importlib.util.find_spec(name).origin).parent
        (linked / name).symlink_to(origin)
        for libs in origin.parent.glob(f"{origin.name}.libs"):  # manylinux wheels' vendored shared libraries
            (linked / libs.name).symlink_to(libs)
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    (pathlib.Path(site) / "deps.pth").write_text(f"{linked}\n")
    return python


def test_the_installed_client_drives_a_server_from_a_bare_environment(tmp_path, wheel, served):
    python = _bare_env(tmp_path, wheel)
    out = subprocess.run([str(python), "-c", DRIVE.replace("PORT", str(served))], capture_output=True, text=True,
                         timeout=180, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "(1, 1, 13) ['torch', 'mujoco', 'sdp', 'e3nn'] True"
