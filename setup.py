"""Builds conformal_pose._core with the project's own CMake (one list of sources and flags, in
python/CMakeLists.txt) and puts it into the wheel next to python/conformal_pose/*.py.

Knobs (environment): CONFORMAL_POSE_JOBS (parallel compile jobs, default 2),
CONFORMAL_POSE_CMAKE_ARGS (more -D options, space separated)."""
import os
import pathlib
import re
import shutil
import subprocess
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = pathlib.Path(__file__).resolve().parent


def version():
    """MAJOR.MINOR.PATCH from core/version.hpp, the one place the version is written."""
    text = (ROOT / "include" / "conformal_pose" / "core" / "version.hpp").read_text()
    parts = [re.search(rf"#define CONFORMAL_POSE_VERSION_{p} (\d+)", text) for p in ("MAJOR", "MINOR", "PATCH")]
    if not all(parts):
        raise RuntimeError("include/conformal_pose/core/version.hpp: a CONFORMAL_POSE_VERSION_* line is missing")
    return ".".join(m.group(1) for m in parts)


class CMakeBuild(build_ext):
    def build_extension(self, ext):
        if shutil.which("cmake") is None:
            raise RuntimeError("cmake not found: the module is built with CMake (Debian: apt-get install cmake, "
                               "or sudo bash tools/install-deps.sh)")
        build = pathlib.Path(self.build_temp).resolve() / "cmake"
        build.mkdir(parents=True, exist_ok=True)
        configure = ["cmake", "-S", str(ROOT), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
                     f"-DPython3_EXECUTABLE={sys.executable}", "-DCONFORMAL_POSE_BUILD_PYTHON=ON",
                     "-DCONFORMAL_POSE_BUILD_TESTS=OFF", "-DCONFORMAL_POSE_BUILD_BENCHMARKS=OFF",
                     "-DCONFORMAL_POSE_BUILD_EXAMPLES=OFF"]
        configure += os.environ.get("CONFORMAL_POSE_CMAKE_ARGS", "").split()
        jobs = os.environ.get("CONFORMAL_POSE_JOBS", "2")
        subprocess.run(configure, check=True)
        subprocess.run(["cmake", "--build", str(build), "--target", "conformal_pose_python", "-j", jobs], check=True)
        built = sorted((build / "python" / "conformal_pose").glob("_core*.so"))
        if len(built) != 1:
            raise RuntimeError(f"{build}/python/conformal_pose: expected one _core*.so, found {built}")
        target = pathlib.Path(self.get_ext_fullpath(ext.name))
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built[0], target)


setup(
    version=version(),
    ext_modules=[Extension("conformal_pose._core", sources=[])],
    cmdclass={"build_ext": CMakeBuild},
    # Under build/ (which git ignores), next to the README's CMake build, never in the source folders.
    options={"build": {"build_base": "build/setuptools"}, "egg_info": {"egg_base": "build/setuptools"}},
    zip_safe=False,
)
