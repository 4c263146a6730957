"""Packaging of the ament_python package hubbeam_ros.

What the bench relies on, checked without ROS:

* package.xml is a valid format-3 manifest of build type ament_python and
  declares every package the code imports (a missing exec_depend passes here
  and fails on the bench, at `rosdep install` or at the first `ros2 run`);
* the requirements files cover the same third-party libraries, and the bench
  pins satisfy the lower bounds;
* every console script of setup.py maps to a module that exists and has
  ``main``;
* `colcon build` (plain and --symlink-install) of the package installs every
  console script under lib/hubbeam_ros (where `ros2 run` looks), with the
  building interpreter in its shebang, plus the message definitions, the
  configuration and the ament index marker under share/.

The colcon builds run on a copy of the tree in a temporary directory, so the
work tree stays clean.
"""

from __future__ import annotations

import ast
import importlib
import json
import importlib.util
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = "hubbeam_ros"

#: The executables that outsiders start (`ros2 run hubbeam_ros NAME`, `hubbeam`).
NODES = (
    "encoder_driver",
    "strain_driver",
    "psd_driver",
    "plant_sim",
    "coarse_controller",
    "fine_controller",
    "supervisor",
    "rig_tf_publisher",
    "daq",
    "amplifier_driver",
)
EXPECTED_SCRIPTS = {"hubbeam": "hubbeam_ros.cli:main", "rig_host": "hubbeam_ros.runtime.rig_host:main"} | {
    n: f"hubbeam_ros.nodes.{n}:main" for n in NODES
}

#: Frozen interface definitions (shared/contract/INTERFACES.md).
FROZEN_MSGS = ("StrainGauges.msg", "PsdSpot.msg", "MotorCommand.msg")

#: Third-party Python libraries: import name -> (pip name, rosdep key).
#: A rosdep key of None means rosdistro has none: the bench gets it from the
#: venv (requirements-ros.txt), see README "On the bench".
PY_LIBS = {
    "numpy": ("numpy", "python3-numpy"),
    "scipy": ("scipy", "python3-scipy"),
    "yaml": ("pyyaml", "python3-yaml"),
    "matplotlib": ("matplotlib", "python3-matplotlib"),
    "control": ("control", "python-control-pip"),
    "rosbags": ("rosbags", "python3-rosbags-pip"),
    "mcap": ("mcap", None),
    "psutil": ("psutil", "python3-psutil"),
    "distributed": ("distributed", None),
    "threadpoolctl": ("threadpoolctl", None),  # no rosdep key; Ubuntu: python3-threadpoolctl (README apt line)
    # pip in the venv: Ubuntu 24.04's python3-numba predates Python 3.12 (package.xml says so)
    "numba": ("numba", None),
}
#: Modules the code may import as fallbacks without declaring them: each
#: arrives with a declared dependency (or the interpreter).
PROVIDED_BY = {
    "compression": "the standard library from Python 3.14 (compression.zstd)",
    "backports": "rosbags (backports.zstd, on Python < 3.14)",
    "zstandard": "mcap",
}
#: Libraries Ubuntu 24.04 packages; the rest are pip-only on the bench.
APT_LIBS = {"numpy", "scipy", "yaml", "matplotlib", "psutil", "threadpoolctl"}


# ---- helpers -----------------------------------------------------------------
def setup_kwargs() -> dict:
    """The keyword arguments setup.py passes to setuptools.setup()."""
    import setuptools

    captured: dict = {}
    real = setuptools.setup
    setuptools.setup = lambda **kw: captured.update(kw)
    cwd = os.getcwd()
    try:
        os.chdir(ROOT)
        import runpy

        runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    finally:
        setuptools.setup = real
        os.chdir(cwd)
    return captured


def console_scripts() -> dict[str, str]:
    out = {}
    for line in setup_kwargs()["entry_points"]["console_scripts"]:
        name, target = (s.strip() for s in line.split("=", 1))
        out[name] = target
    return out


def manifest() -> ET.Element:
    return ET.parse(ROOT / "package.xml").getroot()


def deps(kind: str) -> set[str]:
    """Names in <kind> elements; <depend> counts as every kind but test_depend."""
    tags = [kind] + (["depend"] if kind != "test_depend" else [])
    return {e.text.strip() for t in tags for e in manifest().findall(t)}


def requirement_names(path: Path) -> dict:
    """Requirements of a requirements file by canonical name (packaging.Requirement)."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    reqs = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if line and not line.startswith("-"):
            r = Requirement(line)
            reqs[canonicalize_name(r.name)] = r
    return reqs


def imported_top_modules() -> dict[str, set[str]]:
    """Top-level modules imported anywhere in the package code and launch files."""
    files = sorted((ROOT / PKG).rglob("*.py")) + sorted((ROOT / "launch").glob("*.py"))
    found: dict[str, set[str]] = {}
    for f in files:
        tree = ast.parse(f.read_text(), filename=str(f))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for n in names:
                top = n.split(".")[0]
                if top not in sys.stdlib_module_names and top not in (PKG, "__future__", *PROVIDED_BY):
                    found.setdefault(top, set()).add(str(f.relative_to(ROOT)))
    return found


# ---- package.xml -------------------------------------------------------------
def test_package_xml_is_format3_ament_python():
    m = manifest()
    assert m.tag == "package" and m.get("format") == "3"
    assert m.findtext("name") == PKG
    assert m.findtext("export/build_type") == "ament_python"
    assert "python3-pytest" in deps("test_depend")
    # One version everywhere: package.xml, setup.py, hubbeam_ros.__version__.
    import hubbeam_ros

    assert m.findtext("version") == setup_kwargs()["version"] == hubbeam_ros.__version__
    # catkin_pkg (what colcon-ros and rosdep parse it with) validates it fully.
    parse = pytest.importorskip("catkin_pkg.package").parse_package
    pkg = parse(str(ROOT / "package.xml"))
    assert pkg.package_format == 3 and pkg.get_build_type() == "ament_python"


def test_package_xml_declares_what_the_code_imports():
    run = deps("exec_depend")
    missing = []
    for mod, where in sorted(imported_top_modules().items()):
        if mod in PY_LIBS:
            key = PY_LIBS[mod][1]
            if key is not None and key not in run:
                missing.append(f"{key} (imports {mod}: {', '.join(sorted(where))})")
        elif mod not in run:
            missing.append(
                f"{mod} (imported by {', '.join(sorted(where))}; a ROS package -> "
                "<exec_depend>; a Python library -> PY_LIBS here, requirements*.txt and its rosdep key)"
            )
    assert not missing, "package.xml lacks exec_depend for: " + "; ".join(missing)


def test_package_xml_exec_depends_are_the_contract_ones():
    run = deps("exec_depend")
    needed = {
        "rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "std_srvs", "tf2_ros",
        "tf2_msgs", "geometry_msgs", "robot_state_publisher", "launch", "launch_ros",
        "ros2bag", "rosbag2_storage_mcap", "hubbeam_msgs",
    } | {key for _, key in PY_LIBS.values() if key}
    assert needed <= run, f"missing: {sorted(needed - run)}"


# ---- requirements files ------------------------------------------------------
def test_requirements_cover_the_python_libraries():
    run = requirement_names(ROOT / "requirements.txt")
    ros = requirement_names(ROOT / "requirements-ros.txt")
    bench = requirement_names(ROOT / "requirements-bench-env.txt")
    for mod, (pip_name, _key) in PY_LIBS.items():
        assert pip_name in run, f"requirements.txt lacks {pip_name}"
        # The bench venv gets exactly the libraries apt does not package.
        assert (pip_name in ros) == (mod not in APT_LIBS), f"requirements-ros.txt and {pip_name}"
        assert pip_name in bench, f"requirements-bench-env.txt lacks {pip_name}"
    # The bench venv's bounds are those of requirements.txt.
    for name, req in ros.items():
        assert req.specifier == run[name].specifier, f"{name}: {req} vs {run[name]}"


def test_bench_pins_are_ubuntu_noble_and_satisfy_the_bounds():
    run = requirement_names(ROOT / "requirements.txt")
    bench = requirement_names(ROOT / "requirements-bench-env.txt")
    # Ubuntu 24.04 apt versions (python3-numpy 1:1.26.4, python3-scipy 1.11.4).
    assert str(bench["numpy"].specifier) == "==1.26.4"
    assert str(bench["scipy"].specifier) == "==1.11.4"
    for name, req in run.items():
        (pin,) = bench[name].specifier
        assert pin.operator == "==", f"{name} is not pinned in requirements-bench-env.txt"
        # A lower bound above the bench's apt version would make pip replace
        # the apt build inside the bench venv.
        assert req.specifier.contains(pin.version), f"bench {name}=={pin.version} violates {req}"


# ---- setup.py / setup.cfg ------------------------------------------------------
def test_setup_declares_every_executable():
    assert console_scripts() == EXPECTED_SCRIPTS


def test_setup_cfg_puts_scripts_where_ros2_run_looks():
    from configparser import ConfigParser

    cfg = ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg.get("develop", "script_dir") == "$base/lib/hubbeam_ros"
    assert cfg.get("install", "install_scripts") == "$base/lib/hubbeam_ros"


@pytest.mark.parametrize("script", sorted(EXPECTED_SCRIPTS))
def test_entry_point_module_exists_and_has_main(script):
    """Each executable's module imports without ROS and defines main().

    The node modules are also what the embedded runtime (`hubbeam sim`)
    imports, so they must import where rclpy is absent; rclpy belongs inside
    main() or the runtime's rclpy binding.
    """
    module, func = console_scripts()[script].split(":")
    assert importlib.util.find_spec(module) is not None, f"{module} does not exist (yet)"
    mod = importlib.import_module(module)
    assert callable(getattr(mod, func, None)), f"{module} has no callable {func}()"


# ---- colcon build ----------------------------------------------------------------
class Install(NamedTuple):
    prefix: Path  # install/hubbeam_ros
    symlink: bool  # built with --symlink-install


IGNORE = shutil.ignore_patterns(
    ".git", ".venv*", "build", "install", "log", "bags", "__pycache__", "*.egg-info",
    ".pytest_cache", "*.pyc",
)


@pytest.fixture(scope="module", params=["copy", "symlink"])
def colcon_install(request, tmp_path_factory):
    """Build hubbeam_ros with colcon from a copy of the tree; return the install prefix."""
    if importlib.util.find_spec("colcon_core") is None:
        pytest.skip("colcon is not installed (requirements-test.txt brings colcon-common-extensions)")
    ws = tmp_path_factory.mktemp(f"colcon-{request.param}")
    src = ws / "src" / PKG
    shutil.copytree(ROOT, src, ignore=IGNORE, symlinks=True)
    cmd = [
        sys.executable, "-m", "colcon", "--log-base", str(ws / "log"), "build",
        "--base-paths", str(src), "--packages-select", PKG,
        "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
        "--event-handlers", "console_direct+",
    ]
    if request.param == "symlink":
        cmd.append("--symlink-install")
    env = dict(os.environ, COLCON_HOME=str(ws / "colcon_home"))
    env.pop("COLCON_DEFAULTS_FILE", None)
    r = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"colcon build failed:\n{r.stdout}\n{r.stderr}"
    return Install(ws / "install" / PKG, request.param == "symlink")


def test_colcon_installs_every_executable_in_lib(colcon_install):
    prefix = colcon_install.prefix
    libdir = prefix / "lib" / PKG
    for name in EXPECTED_SCRIPTS:
        exe = libdir / name
        assert exe.is_file(), f"{exe} missing (ros2 run hubbeam_ros {name} would fail)"
        assert os.access(exe, os.X_OK)
        # The shebang is the interpreter colcon ran under: on the bench, build
        # with the venv's `python -m colcon` so the nodes see its packages.
        assert exe.read_text().splitlines()[0] == "#!" + sys.executable
    assert not (prefix / "bin").exists() or not any((prefix / "bin").iterdir())


def test_colcon_installs_share_files(colcon_install):
    share = colcon_install.prefix / "share" / PKG
    assert (colcon_install.prefix / "share/ament_index/resource_index/packages" / PKG).is_file()
    assert (share / "package.xml").read_bytes() == (ROOT / "package.xml").read_bytes()
    for pattern in ("config/*.yaml", "launch/*.py", "urdf/*"):
        for f in ROOT.glob(pattern):
            if f.is_file():
                rel = f.relative_to(ROOT)
                assert (share / rel).read_bytes() == f.read_bytes(), f"{rel} not installed"


def test_colcon_installs_the_message_definitions(colcon_install):
    share = colcon_install.prefix / "share" / PKG / "msg_defs"
    for name in FROZEN_MSGS:
        assert (ROOT / "msg_defs/msg" / name).is_file(), f"msg_defs/msg/{name} missing"
    sources = sorted(ROOT.glob("msg_defs/msg/*.msg")) + sorted(ROOT.glob("msg_defs/srv/*.srv"))
    for f in sources:
        rel = f.relative_to(ROOT / "msg_defs")
        assert (share / rel).read_bytes() == f.read_bytes(), f"msg_defs/{rel} not installed"


def test_colcon_install_space_runs_without_the_source_tree(colcon_install, tmp_path):
    """The install space works on its own: only its site-packages on the path, cwd elsewhere."""
    prefix = colcon_install.prefix
    (site,) = prefix.glob("lib/python3*/site-packages")
    env = dict(os.environ, PYTHONPATH=str(site))
    env.pop("HUBBEAM_MSG_DEFS", None)
    probe = subprocess.run(
        [sys.executable, "-c", "import hubbeam_ros; from hubbeam_ros.nodes.messages import msg_defs_dir; "
         "print(hubbeam_ros.__file__); print(msg_defs_dir())"],
        cwd=tmp_path, env=env, capture_output=True, text=True,
    )
    assert probe.returncode == 0, probe.stderr
    package_file, defs = (Path(line) for line in probe.stdout.split())
    assert (defs / "msg/StrainGauges.msg").is_file()
    if not colcon_install.symlink:
        # A copy, not a link back to the sources: the code and the message
        # definitions come from the install space.
        assert package_file.is_relative_to(prefix), probe.stdout
        assert defs == prefix / "share" / PKG / "msg_defs", probe.stdout
    hubbeam = str(prefix / "lib" / PKG / "hubbeam")
    r = subprocess.run([hubbeam, "--help"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"hubbeam --help failed:\n{r.stdout}\n{r.stderr}"
    assert r.stdout.startswith("usage: hubbeam")
    # The installed package finds its own config/rig.yaml (share/hubbeam_ros/config).
    r = subprocess.run([hubbeam, "model", "--json"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"hubbeam model --json failed:\n{r.stdout}\n{r.stderr}"
    assert {"hub_free", "hub_spring", "hub_clamped"} <= set(json.loads(r.stdout))
