"""pip install ./python --no-build-isolation: the package `sedloss` with its extension sedloss._C,
compiled from the same sources as the CMake build (python/CMakeLists.txt) with
torch.utils.cpp_extension, against the torch that is installed (Debian: python3-torch).
Needs a C++17 compiler, pybind11 and libpng headers (Debian: pybind11-dev, libpng-dev) and
nlohmann-json (nlohmann-json3-dev). The version is the one of the top CMakeLists.txt."""
import glob
import os
import re

from setuptools import setup
from torch.utils.cpp_extension import BuildExtension, CppExtension

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def project_version():
    with open(os.path.join(ROOT, "CMakeLists.txt"), encoding="utf-8") as f:
        match = re.search(r"project\(\s*sedloss\s+VERSION\s+([0-9.]+)", f.read())
    if not match:
        raise RuntimeError("no project(sedloss VERSION ...) in the top CMakeLists.txt")
    return match.group(1)


def sources(folder):
    return sorted(glob.glob(os.path.join(ROOT, folder, "*.cpp")))


VERSION = project_version()
extension = CppExtension(
    "sedloss._C",
    sources("python/src") + sources("adapters/torch/src") + sources("src/io")
    + sources("src/evaluation"),
    include_dirs=[os.path.join(ROOT, d) for d in
                  ("include", "adapters/torch/include", "src/evaluation/include", "src/io")],
    define_macros=[("SEDLOSS_VERSION", f'"{VERSION}"')],
    libraries=["png"],
    extra_compile_args=["-std=c++17", "-O2", "-g0", "-fopenmp", "-DNDEBUG"],
    extra_link_args=["-fopenmp"],
)

setup(
    name="sedloss",
    version=VERSION,
    description="The SEDNet loss (CVPR 2023) with analytic gradients, and stereo uncertainty "
                "metrics, for PyTorch",
    license="MIT",
    packages=["sedloss"],
    ext_modules=[extension],
    cmdclass={"build_ext": BuildExtension},
    python_requires=">=3.8",
    zip_safe=False,
)
