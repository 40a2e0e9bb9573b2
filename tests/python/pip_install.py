"""The pip route: `pip install ./python --no-build-isolation` into a temporary virtual
environment (--system-site-packages, for the system's torch), then the installed package
against the plain-torch oracle, from outside the source tree.

usage: pip_install.py SOURCE_ROOT
Builds from a copy of the sources the package needs, so the source tree gets no build files.
Exit 0 on success, 77 (skipped, with the reason) when this machine cannot build offline
(no venv / setuptools / wheel, or pip wants the network), 1 on a failure.
"""
import os
import shutil
import subprocess
import sys
import tempfile

SKIP = 77
root = os.path.abspath(sys.argv[1])
here = os.path.dirname(os.path.abspath(__file__))


def skip(why):
    print(f"skipped: {why}")
    sys.exit(SKIP)


for module in ("venv", "setuptools", "wheel", "pip"):
    try:
        __import__(module)
    except ImportError:
        skip(f"{sys.executable} has no {module} (Debian: python3-venv, python3-setuptools, "
             "python3-wheel, python3-pip)")

with tempfile.TemporaryDirectory(prefix="sedloss-pip-") as tmp:
    src = os.path.join(tmp, "src")
    ignore = shutil.ignore_patterns("build", "*.egg-info", "__pycache__")
    os.makedirs(os.path.join(src, "src"))
    os.makedirs(os.path.join(src, "adapters"))
    shutil.copy(os.path.join(root, "CMakeLists.txt"), src)
    for part in ("include", "python", "adapters/torch", "src/io", "src/evaluation"):
        shutil.copytree(os.path.join(root, part), os.path.join(src, part), ignore=ignore)
    env_dir = os.path.join(tmp, "venv")
    made = subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", env_dir],
                          capture_output=True, text=True)
    if made.returncode != 0:
        skip(f"python -m venv failed: {made.stderr.strip()}")
    python = os.path.join(env_dir, "bin", "python")
    env = dict(os.environ, MAX_JOBS=os.environ.get("MAX_JOBS", "2"), PIP_NO_INDEX="1",
               PIP_DISABLE_PIP_VERSION_CHECK="1")
    ccache = shutil.which("ccache")
    if ccache:  # repeated runs compile from the cache: ccache in the compiler's name
        bin_dir = os.path.join(tmp, "ccache-bin")
        os.makedirs(bin_dir)
        os.symlink(ccache, os.path.join(bin_dir, "c++"))
        env.update(PATH=bin_dir + os.pathsep + env.get("PATH", ""), CCACHE_BASEDIR=src,
                   CCACHE_NOHASHDIR="1")
        env.pop("CXX", None)
    install = subprocess.run([python, "-m", "pip", "install", "--no-build-isolation",
                              "--no-deps", os.path.join(src, "python")],
                             capture_output=True, text=True, env=env, cwd=tmp)
    print(install.stdout[-4000:], install.stderr[-8000:])
    if install.returncode != 0:
        text = install.stdout + install.stderr
        if any(s in text for s in ("No matching distribution", "Could not find a version",
                                   "NewConnectionError", "Network is unreachable")):
            skip("pip could not build offline")
        sys.exit(1)
    check = subprocess.run(
        [python, os.path.join(here, "pip_check.py"), here], capture_output=True, text=True,
        cwd=tmp, env=dict(os.environ, PYTHONPATH="", OMP_NUM_THREADS="1"))
    print(check.stdout, check.stderr)
    sys.exit(0 if check.returncode == 0 else 1)
