#!/usr/bin/env bash
# The whole test suite: install what is missing, build (warnings are errors), run ctest, pip-install
# the Python package into a venv and run its pytest suite on the installed copy, build its wheel,
# build the C++ and Python API references (warnings fatal) and run the documents' examples, then
# build and run the core's tests again under AddressSanitizer + UndefinedBehaviorSanitizer, the
# batch pool under ThreadSanitizer, then the fuzzers. Each stage's time goes to stderr.
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=2
stage_start=$SECONDS
stages=()
# Each stage's time goes to stderr as it ends, and all of them again as the last lines (also when a
# stage fails), so the tail of a CI log says where the time went.
stage() { stages+=("run-tests: $1 took $((SECONDS - stage_start)) s"); echo "${stages[-1]}" >&2; stage_start=$SECONDS; }
summary() {
  local rc=$?
  { printf '%s\n' "${stages[@]}"; echo "run-tests: total $SECONDS s, exit $rc"; } >&2
}
trap summary EXIT
bash tools/install-deps.sh
stage "install-deps"

# The Python module is built once, by pip below (a plain configure builds it too when pybind11 and
# numpy are found; here that would compile it twice).
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DCONFORMAL_POSE_BUILD_PYTHON=OFF
cmake --build build -j"$jobs"
stage "Release build"
(cd build && ctest --output-on-failure -j"$jobs")
stage "Release ctest"

# Python: install the package the README way, with pip into a fresh virtual environment (offline:
# --no-build-isolation --no-index; numpy, pytest and torch come from Debian through
# --system-site-packages), then pytest on the INSTALLED copy (run from python/tests; neither the
# source tree nor a build tree is on sys.path, and CONFORMAL_POSE_EXPECT_INSTALLED makes a test check
# where conformal_pose was imported from). The CLI of the build above is the reference the parity
# tests compare with. Any non-zero pytest exit fails, including 5 (no tests collected). The wheel
# (python3 -m build) reuses pip's CMake build, and must install into another fresh venv and import.
venv=build/venv
rm -rf "$venv" build/venv-wheel build/dist
/usr/bin/python3 -m venv --system-site-packages "$venv"
quiet() {  # runs "$@" with its output in log $1, which is shown (its tail) only on failure
  local log=$1; shift
  "$@" > "$log" 2>&1 || { rc=$?; echo "run-tests: '$*' failed (exit $rc); the last lines of $log:" >&2; tail -n 40 "$log" >&2; exit "$rc"; }
}
quiet build/pip-install.log "$venv/bin/pip" install --no-build-isolation --no-index .
quiet build/wheel.log /usr/bin/python3 -m build --wheel --no-isolation --outdir build/dist .
/usr/bin/python3 -m venv --system-site-packages build/venv-wheel
quiet build/wheel-install.log build/venv-wheel/bin/pip install --no-index build/dist/conformal_pose-*.whl
(cd / && "$OLDPWD/build/venv-wheel/bin/python" -c \
   "import sys, conformal_pose.torch as t; assert t.__file__.startswith(sys.prefix + '/'), t.__file__")
(cd python/tests && CONFORMAL_POSE_CLI="$PWD/../../build/examples/conformal-pose" CONFORMAL_POSE_EXPECT_INSTALLED=1 \
   CONFORMAL_POSE_EXPECT_PREFIX="$PWD/../../$venv" "$PWD/../../$venv/bin/python" -m pytest -q -p no:cacheprovider .) || { rc=$?; echo "run-tests: pytest failed (exit $rc; 5 = no tests collected)" >&2; exit "$rc"; }
stage "Python pip install + wheel + pytest"

# The documents: the C++ reference (doxygen; any warning, such as an undocumented public function or
# parameter, fails), the Python reference from the installed package's docstrings, and every code
# block of README.md and docs/*.md marked `run`: C++ built against the installed headers through
# find_package, Python in the venv above.
rm -rf build/docs build/doc-prefix
mkdir -p build/docs
doxygen docs/Doxyfile || { echo "run-tests: doxygen failed; its warnings:" >&2; cat build/docs/doxygen-warnings.txt >&2; exit 1; }
"$venv/bin/python" tools/python_api_doc.py --out build/docs/python
quiet build/doc-install.log cmake --install build --prefix build/doc-prefix
/usr/bin/python3 tests/run_doc_code.py --repo . --prefix build/doc-prefix --python "$venv/bin/python" --jobs "$jobs"
stage "docs: API references + examples"

# Sanitized: -O1 without NDEBUG so internal assertions are on too; -g1 (line tables: symbolized
# stack traces with file:line, 27 % less compile time than -g). On the programs of the estimator,
# LM, IFT and propagation (the code that swaps and reuses buffers: PoseSolution, RefineWorkspace,
# the Linearization swap, the region's storage): the rest run in the Release stage above, and the
# CLI and the whole core API (EPnP, P3P, scores, calibration, regions, the pipeline) run under the
# same sanitizers in the fuzzers below. Each test program costs 1.5 to 4 min to compile on this
# 2-core machine, most of it instantiating EPnP and Eigen's solvers, so the list stays short.
# Header-only (CONFORMAL_POSE_BUILD_COMPILED=OFF), as the TSan build and the fuzzers: the Release
# stage runs every test against conformal_pose::compiled, these the same code instantiated in each
# test's own file.
asan_tests=(test_pose_estimator test_refine test_ift test_propagation)
cmake -S . -B build-asan -DCONFORMAL_POSE_SANITIZE=ON -DCONFORMAL_POSE_BUILD_COMPILED=OFF -DCONFORMAL_POSE_BUILD_BENCHMARKS=OFF \
      -DCONFORMAL_POSE_BUILD_EXAMPLES=OFF -DCONFORMAL_POSE_BUILD_PYTHON=OFF -DCMAKE_BUILD_TYPE= -DCMAKE_CXX_FLAGS="-O1 -g1"
# The Makefile generator builds several --target goals one after another (its top level is
# .NOTPARALLEL) and each of these is one translation unit: two builds side by side use both cores.
cmake --build build-asan --target conformal_pose_catch_main
half=$(( (${#asan_tests[@]} + 1) / 2 ))
cmake --build build-asan --target "${asan_tests[@]:0:$half}" & first=$!
cmake --build build-asan --target "${asan_tests[@]:$half}" || { wait "$first" || true; exit 1; }
wait "$first"
stage "ASan build"
asan_regex="^($(IFS='|'; echo "${asan_tests[*]}")):"
(cd build-asan && ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
   ctest --output-on-failure -j"$jobs" -R "$asan_regex")
stage "ASan ctest"

# ThreadSanitizer on the batch pool: results on 2 and 4 threads, and the Python bindings' pattern
# (4 threads calling one estimator's batch and the correspondence batch at once, GIL released),
# rebuilt in C++. One translation unit: the programs that run the pool.
cmake -S . -B build-tsan -DCONFORMAL_POSE_SANITIZE_THREAD=ON -DCONFORMAL_POSE_BUILD_COMPILED=OFF -DCONFORMAL_POSE_BUILD_BENCHMARKS=OFF \
      -DCONFORMAL_POSE_BUILD_EXAMPLES=OFF -DCONFORMAL_POSE_BUILD_PYTHON=OFF -DCONFORMAL_POSE_TEST_X86_64_V3=OFF \
      -DCMAKE_BUILD_TYPE= -DCMAKE_CXX_FLAGS="-O1 -g1"
cmake --build build-tsan --target test_batch_threads -j"$jobs"
(cd build-tsan && TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1 ctest --output-on-failure -R '^test_batch_threads:')
stage "TSan build + ctest"

# libFuzzer targets (clang-14, ASan + UBSan): the regression corpus, then a fixed number of inputs
# each (about 45 s), the same inputs on every machine.
bash tools/run-fuzz.sh fixed
stage "fuzzers"
