#!/usr/bin/env python3
"""The code blocks of README.md and docs/*.md that are marked `run` compile and run as written.

A block opened by ```cpp run is a whole program: it is built in a scratch CMake project that finds
the INSTALLED package (find_package(conformal_pose CONFIG REQUIRED) with --prefix on
CMAKE_PREFIX_PATH; its compiled mode) and run from the repository root. A block opened by
```python run is run by --python (the venv the package was pip-installed into) from the repository
root. Each must exit 0 within --timeout seconds; its output is printed. Blocks not marked `run`
(fragments, sketches) are not touched. Fewer than --min-cpp or --min-python marked blocks fail the run, so that a rewrite of
the documents cannot make this test vacuous.

    run_doc_code.py --repo DIR --prefix INSTALL_PREFIX --python VENV_PYTHON [--jobs 2]
"""
import argparse
import pathlib
import subprocess
import sys
import tempfile

CMAKE_PROJECT = """cmake_minimum_required(VERSION 3.16)
project(doc_example CXX)
find_package(conformal_pose CONFIG REQUIRED)
add_executable(doc_example main.cpp)
target_link_libraries(doc_example PRIVATE conformal_pose::compiled)  # as the README says to
target_compile_options(doc_example PRIVATE -Wall -Wextra -Werror)
"""


def blocks(doc):
    """(language, first line number, code) of every block of `doc` whose fence says `run`."""
    out, current, lines = [], None, doc.read_text().splitlines()
    for number, line in enumerate(lines, 1):
        fence = line.strip()
        if not fence.startswith("```"):
            if current is not None:
                current[2].append(line)
            continue
        if current is not None:  # a closing fence
            if current[0]:
                out.append((current[0], current[1], "\n".join(current[2]) + "\n"))
            current = None
            continue
        words = fence[3:].split()
        marked = len(words) >= 2 and words[1] == "run"
        if marked and words[0] not in ("cpp", "python"):
            sys.exit(f"{doc}:{number}: only cpp and python blocks can be marked run, not {words[0]!r}")
        current = [words[0] if marked else None, number + 1, []]
    if current is not None:
        sys.exit(f"{doc}: a code block opened at line {current[1] - 1} is never closed")
    return out


def run(cmd, cwd, timeout, where):
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        print(f"FAIL {where}: {' '.join(map(str, cmd))} exited {p.returncode}\n{p.stdout[-3000:]}{p.stderr[-3000:]}")
        return False
    return True


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", required=True, type=pathlib.Path)
    ap.add_argument("--prefix", required=True, type=pathlib.Path, help="where the package was cmake --install'ed")
    ap.add_argument("--python", required=True, help="the interpreter of the venv the package was pip-installed into")
    ap.add_argument("--jobs", default="2")
    ap.add_argument("--timeout", type=float, default=900)
    ap.add_argument("--min-cpp", type=int, default=1)
    ap.add_argument("--min-python", type=int, default=1)
    a = ap.parse_args()
    repo = a.repo.resolve()
    docs = [repo / "README.md"] + sorted((repo / "docs").glob("*.md"))
    found = [(doc, lang, line, code) for doc in docs for lang, line, code in blocks(doc)]
    counts = {lang: sum(1 for _, l, _, _ in found if l == lang) for lang in ("cpp", "python")}
    if counts["cpp"] < a.min_cpp or counts["python"] < a.min_python:
        sys.exit(f"README.md and docs/*.md mark {counts['cpp']} cpp and {counts['python']} python blocks `run`; "
                 f"expected at least {a.min_cpp} and {a.min_python}")
    failures = 0
    with tempfile.TemporaryDirectory(prefix="cp_doc_code_") as tmp:
        for k, (doc, lang, line, code) in enumerate(found):
            where = f"{doc.relative_to(repo)}:{line}"
            work = pathlib.Path(tmp) / f"block{k}"
            work.mkdir()
            if lang == "cpp":
                (work / "main.cpp").write_text(code)
                (work / "CMakeLists.txt").write_text(CMAKE_PROJECT)
                ok = (run(["cmake", "-S", work, "-B", work / "build", "-DCMAKE_BUILD_TYPE=Release",
                           f"-DCMAKE_PREFIX_PATH={a.prefix.resolve()}"], repo, a.timeout, where)
                      and run(["cmake", "--build", work / "build", "-j", a.jobs], repo, a.timeout, where))
                cmd = [work / "build" / "doc_example"]
            else:
                (work / "example.py").write_text(code)
                ok, cmd = True, [a.python, work / "example.py"]
            if ok:
                p = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=a.timeout)
                ok = p.returncode == 0
                text = (p.stdout + p.stderr).strip()
                print(f"{'ok  ' if ok else 'FAIL'} {where} ({lang}){'' if ok else f': exit {p.returncode}'}\n  "
                      + text.replace("\n", "\n  "))
            failures += not ok
    print(f"{len(found) - failures} passed, {failures} failed ({counts['cpp']} cpp, {counts['python']} python)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
