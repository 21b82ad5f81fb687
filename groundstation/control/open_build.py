"""Builds OpEn's Rust solver for an NMPC problem once, and finds it again by a hash.

Why a cache keyed by a hash: cargo's first build of OpEn's crates takes minutes on a busy
machine, and every mission with the same horizon, model, weights, bounds and solver tolerances
solves the same problem. The key covers exactly what opengen bakes into the Rust code; the time
budget does not enter it, because the generated code is patched (:func:`_patch_runtime_budget`)
to take the budget per call, so all missions and tests share one build.

Why we run cargo ourselves instead of opengen's ``build()``: opengen builds the optimizer crate
and then its Python bindings in two target folders, compiling OpEn and its dependencies twice.
Here opengen only generates; one ``cargo build --release`` of the bindings (which depend on the
optimizer crate by path) compiles everything once, into a target folder shared by all keys, so
a second problem only recompiles its own two crates.

Layout under the cache folder: ``target/`` (cargo's), ``<key>/nmpc_uav/`` (the generated
project), ``<key>/nmpc_uav.so`` (the loadable bindings) and ``<key>/build.json`` (what was
built, how long it took). Run ``python -m groundstation.control.open_build MISSION...`` (what
``make setup`` does) to build for missions ahead of flying them.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..mission.schema import NmpcSettings
from . import problem as problem_module
from .errors import SolverUnavailableError
from .problem import NmpcProblem, opengen_problem

OPTIMIZER_NAME = "nmpc_uav"
OPEN_VERSION = "0.12.0"  # optimization_engine on crates.io that opengen 0.11's templates target
CACHE_ENV = "AERIAL_PRINT_OPEN_CACHE"
# Bumped whenever the generated code or our patch of it changes meaning (part of the key).
LAYOUT_VERSION = 2
# L-BFGS acceptance: OpEn's absolute s'y > 1e-10 rejects nearly every pair close to this
# problem's solution (see panoc.py); the CBFGS test ys / |s|^2 >= 1e-8 |r| stays on, which is
# relative to the residual, so only the absolute floor is lowered.
CBFGS_ALPHA, CBFGS_EPSILON, SY_EPSILON = 1.0, 1e-8, 1e-30
# A long default: the budget of each call is set at run time by the patched bindings.
BUILT_IN_DURATION_MICROS = 1_000_000


@dataclass(frozen=True)
class BuiltSolver:
    """Where a built solver lives and whether this call built it (and in how many seconds)."""

    library: Path
    key: str
    built: bool
    build_seconds: float


def default_cache_dir() -> Path:
    """``$AERIAL_PRINT_OPEN_CACHE``, else ``.cache/open`` of the source checkout (git-ignored),
    else ``~/.cache/aerial-print/open`` for an installed package."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    repo = Path(__file__).resolve().parents[2]
    if (repo / "pyproject.toml").is_file() and os.access(repo, os.W_OK):
        return repo / ".cache" / "open"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "aerial-print" / "open"


def cache_dir_for(settings: NmpcSettings) -> Path:
    return Path(settings.open_rust_dir) if settings.open_rust_dir else default_cache_dir()


def solver_configuration(settings: NmpcSettings):  # -> og.config.SolverConfiguration
    """opengen's SolverConfiguration with the mission's ALM/PANOC settings (budget: run time)."""
    import opengen as og

    return (og.config.SolverConfiguration()
            .with_tolerance(settings.tolerance)
            .with_initial_tolerance(max(settings.initial_tolerance, settings.tolerance))
            .with_delta_tolerance(settings.constraints_tolerance)
            .with_lbfgs_memory(settings.lbfgs_memory)
            .with_max_inner_iterations(settings.max_iterations)
            .with_max_outer_iterations(settings.max_outer_iterations)
            .with_initial_penalty(settings.initial_penalty)
            .with_penalty_weight_update_factor(settings.penalty_update_factor)
            .with_inner_tolerance_update_factor(settings.inner_tolerance_update_factor)
            .with_sufficient_decrease_coefficient(settings.sufficient_decrease_coefficient)
            .with_cbfgs_parameters(CBFGS_ALPHA, CBFGS_EPSILON, SY_EPSILON)
            .with_max_duration_micros(BUILT_IN_DURATION_MICROS))


def problem_key(settings: NmpcSettings) -> str:
    """Hash of everything the generated Rust code depends on (not the time budget)."""
    import opengen

    problem = NmpcProblem.from_settings(settings)
    content = {
        "layout": LAYOUT_VERSION,
        # the CasADi formulation that opengen turns into C
        "formulation": hashlib.sha256(Path(problem_module.__file__).read_bytes()).hexdigest(),
        "opengen": getattr(opengen, "__version__", "") or _dist_version("opengen"),
        "open": OPEN_VERSION,
        "horizon": problem.horizon,
        "model": [float(v) for v in problem.model.as_array()[:9]],
        "weights": [float(v) for v in problem.weights],
        "u_min": [float(v) for v in problem.u_min],
        "u_max": [float(v) for v in problem.u_max],
        "rate_max": problem.rate_max,
        "solver": [settings.tolerance, settings.initial_tolerance, settings.constraints_tolerance,
                   settings.lbfgs_memory, settings.max_iterations, settings.max_outer_iterations,
                   settings.initial_penalty, settings.penalty_update_factor,
                   settings.inner_tolerance_update_factor,
                   settings.sufficient_decrease_coefficient,
                   CBFGS_ALPHA, CBFGS_EPSILON, SY_EPSILON],
    }
    text = json.dumps(content, sort_keys=True).encode()
    return hashlib.sha256(text).hexdigest()[:16]


def _dist_version(name: str) -> str:
    from importlib.metadata import version

    return version(name)


def library_path(settings: NmpcSettings, cache_dir: Path | None = None) -> Path:
    """Where the built bindings of this problem are (whether or not they exist yet)."""
    cache = cache_dir or cache_dir_for(settings)
    return cache / problem_key(settings) / f"{OPTIMIZER_NAME}.so"


def generate_project(settings: NmpcSettings, out_dir: Path) -> Path:
    """Let opengen write the Rust project (no build); returns its folder, patched."""
    import opengen as og

    problem = NmpcProblem.from_settings(settings)
    meta = og.config.OptimizerMeta().with_optimizer_name(OPTIMIZER_NAME)
    build_config = (og.config.BuildConfiguration()
                    .with_build_directory(str(out_dir))
                    .with_build_mode("release")
                    .with_open_version(OPEN_VERSION)
                    .with_build_python_bindings())
    (og.builder.OpEnOptimizerBuilder(opengen_problem(problem), meta, build_config,
                                     solver_configuration(settings))
     .with_generate_not_build_flag(True)
     .with_verbosity_level(0)
     .build())
    project = Path(out_dir) / OPTIMIZER_NAME
    _patch_runtime_budget(project)
    return project


def _replace_once(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    if text.count(old) != 1:
        raise SolverUnavailableError(
            f"opengen's generated {path.name} is not the one this code patches (looked for "
            f"{old.strip()[:60]!r}); pin opengen to the version in pyproject.toml")
    path.write_text(text.replace(old, new))


def _patch_runtime_budget(project: Path) -> None:
    """Make OpEn's ``max_duration`` a per-call argument of the Python bindings.

    opengen bakes the budget into a constant; missions differ only in their budget, so without
    this every budget would be a separate minutes-long build. The bindings store the budget in an
    atomic of the optimizer crate right before each solve (the GIL serialises the calls)."""
    lib = project / "src" / "lib.rs"
    _replace_once(lib, f"const MAX_DURATION_MICROS: u64 = {BUILT_IN_DURATION_MICROS};",
                  "pub static MAX_DURATION_MICROS: std::sync::atomic::AtomicU64 = "
                  f"std::sync::atomic::AtomicU64::new({BUILT_IN_DURATION_MICROS});")
    _replace_once(lib, "std::time::Duration::from_micros(MAX_DURATION_MICROS)",
                  "std::time::Duration::from_micros("
                  "MAX_DURATION_MICROS.load(std::sync::atomic::Ordering::Relaxed))")
    bindings = project / f"python_bindings_{OPTIMIZER_NAME}" / "src" / "lib.rs"
    _replace_once(bindings,
                  "        initial_penalty: Option<f64>,\n    ) -> PyResult<SolverResponse> {",
                  "        initial_penalty: Option<f64>,\n"
                  "        max_duration_micros: Option<u64>,\n"
                  "    ) -> PyResult<SolverResponse> {\n"
                  "        if let Some(budget) = max_duration_micros {\n"
                  f"            {OPTIMIZER_NAME}::MAX_DURATION_MICROS.store(budget.max(1), "
                  "std::sync::atomic::Ordering::Relaxed);\n"
                  "        }")


def find_cargo() -> str | None:
    """cargo on PATH, else rustup's ``$CARGO_HOME/bin/cargo`` (``~/.cargo``): a CI shell that
    did not read the login profile may lack it on PATH."""
    found = shutil.which("cargo")
    if found:
        return found
    home = Path(os.environ.get("CARGO_HOME") or Path.home() / ".cargo")
    candidate = home / "bin" / "cargo"
    return str(candidate) if candidate.is_file() and os.access(candidate, os.X_OK) else None


def cargo_available() -> bool:
    return find_cargo() is not None


NO_CARGO = ("OpEn: cargo is not on PATH nor in $CARGO_HOME/bin, so OpEn's Rust solver is not "
            "built; the embedded solver (nmpc.backend = \"embedded\") remains")


@contextlib.contextmanager
def _locked(cache: Path) -> Iterator[None]:
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / ".lock", "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def ensure_built(settings: NmpcSettings, cache_dir: Path | None = None,
                 log=None) -> BuiltSolver:
    """The built solver of this problem: from the cache, or built now (minutes, once).

    Raises :class:`SolverUnavailableError` without cargo or when the build fails; ``log``
    (a callable taking one line) hears about a build before it starts."""
    cache = Path(cache_dir) if cache_dir else cache_dir_for(settings)
    key = problem_key(settings)
    library = cache / key / f"{OPTIMIZER_NAME}.so"
    if library.is_file():
        return BuiltSolver(library, key, built=False, build_seconds=0.0)
    cargo = find_cargo()
    if cargo is None:
        raise SolverUnavailableError(NO_CARGO)
    with _locked(cache):
        if library.is_file():  # another process built it while we waited
            return BuiltSolver(library, key, built=False, build_seconds=0.0)
        if log is not None:
            log(f"OpEn: building the Rust solver for problem {key} (cargo, release; the "
                f"first build takes minutes)")
        start = time.perf_counter()
        work = cache / key
        shutil.rmtree(work, ignore_errors=True)
        project = generate_project(settings, work)
        bindings = project / f"python_bindings_{OPTIMIZER_NAME}"
        target = cache / "target"
        env = dict(os.environ, CARGO_TARGET_DIR=str(target),
                   PATH=os.pathsep.join([str(Path(cargo).parent), os.environ.get("PATH", "")]))
        proc = subprocess.run([cargo, "build", "--release", "--quiet"], cwd=bindings, env=env,
                              capture_output=True, text=True)
        (work / "cargo.log").write_text(proc.stdout + proc.stderr)
        if proc.returncode != 0:
            tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
            raise SolverUnavailableError(
                f"OpEn: cargo could not build the Rust solver ({tail}); full log in "
                f"{work / 'cargo.log'}; the embedded solver remains")
        _check_crates_io_only(bindings / "Cargo.lock")
        built = target / "release" / f"lib{OPTIMIZER_NAME}.so"
        staged = library.with_suffix(".so.tmp")
        shutil.copyfile(built, staged)
        os.replace(staged, library)
        seconds = time.perf_counter() - start
        (work / "build.json").write_text(json.dumps(
            {"key": key, "build_seconds": round(seconds, 1), "open_version": OPEN_VERSION,
             "horizon": settings.horizon}, indent=1))
        return BuiltSolver(library, key, built=True, build_seconds=seconds)


def _check_crates_io_only(lock_file: Path) -> None:
    """Every dependency must come from crates.io (no git or path sources beyond our own)."""
    sources = [line.split("=", 1)[1].strip().strip('"') for line in
               lock_file.read_text().splitlines() if line.startswith("source = ")]
    foreign = sorted({s for s in sources if not s.startswith("registry+")})
    if foreign:
        raise SolverUnavailableError(f"OpEn: dependencies from outside crates.io: {foreign}")


def main(argv: list[str] | None = None) -> int:
    """``make setup``'s step: build the solver for each mission's NMPC (one per problem).

    Without cargo, or when cargo fails, it prints one line and succeeds: the embedded solver
    needs no build, and a mission that asks for OpEn is told the same line."""
    from ..mission import load_mission

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("missions", nargs="*", type=Path, help="mission TOML files")
    parser.add_argument("--cache", type=Path, default=None, help="cache folder")
    args = parser.parse_args(argv)
    if not cargo_available():
        print(NO_CARGO)
        return 0
    settings = [load_mission(m).nmpc for m in args.missions] or [NmpcSettings()]
    seen: set[str] = set()
    for s in settings:
        key = problem_key(s)
        if key in seen:
            continue
        seen.add(key)
        try:
            result = ensure_built(s, args.cache, log=print)
        except SolverUnavailableError as exc:  # not fatal: the embedded solver needs no build
            print(exc)
            return 0
        state = (f"built in {result.build_seconds:.0f} s" if result.built else "cached")
        print(f"OpEn: solver for problem {key} {state}: {result.library}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
