"""The compiled NLP library: same functions as the symbolic graph, cached, and a safe fallback."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import casadi as ca
import numdifftools as nd
import numpy as np
import pytest

from planner.leg.compiled import compile_nlp, compile_nlps, compiler, compiling_in_background
from planner.leg.problem import LegProblem, LegShape
from planner.leg.transcription import (
    LegTranscription,
    clear_transcriptions,
    popup_shapes,
    shapes_of,
    transcription_for,
)
from planner.mission import leg_boundary
from planner.scenario import load_scenario

SMALL = {"intervals": 4, "collocation_points": 12, "constraint_points": 12}
needs_compiler = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc) on this machine")


def _small_leg() -> tuple[LegTranscription, LegProblem]:
    """fig8's leg on a coarse grid with one radar: quick to compile, every constraint kind."""
    scenario = load_scenario("fig8")
    solver = scenario.solver.model_copy(update=SMALL)
    radars = scenario.radars[1:]
    shape = LegShape.of(len(radars), solver, scenario.guidance, scenario.objective)
    boundary = leg_boundary(scenario, 0, None)
    return LegTranscription(shape), LegProblem(
        boundary, scenario.vehicle, radars, scenario.objective, solver
    )


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("LOWOBS_NLP_CACHE", str(tmp_path))
    monkeypatch.setenv("LOWOBS_NLP_COMPILE", "auto")
    return tmp_path


@needs_compiler
def test_compiled_functions_equal_the_graph_and_the_hessian_matches_differences(
    cache: Path, rng: np.random.Generator
) -> None:
    tr, problem = _small_leg()
    assert tr.compiled.status == "compiled" and tr.library is not None
    assert tr.library.parent == cache
    symbolic = ca.nlpsol("s", "ipopt", tr.nlp, {"expand": False})
    par = tr.parameters(problem)
    x = tr.guess(problem.boundary, 20.0) + rng.normal(0, 0.01, tr.n_x)
    lam_g = rng.normal(0, 1, tr.n_g)
    for name in ("nlp_grad_f", "nlp_jac_g", "nlp_hess_l"):
        ours = ca.external(name, str(tr.library))
        theirs = symbolic.get_function(name)
        args = [ca.DM(v) for v in (x, par, 1.0, lam_g)][: ours.n_in()]
        for a, b in zip(ours.call(args), theirs.call(args), strict=True):
            np.testing.assert_allclose(
                np.asarray(ca.densify(a)), np.asarray(ca.densify(b)), rtol=1e-10, atol=1e-12
            )
    # The compiled Hessian of the Lagrangian against differences of its compiled gradient.
    grad_f, jac_g = (
        ca.external("nlp_grad_f", str(tr.library)),
        ca.external("nlp_jac_g", str(tr.library)),
    )

    def lagrangian_gradient(z: np.ndarray) -> np.ndarray:
        gf = np.asarray(grad_f(z, par)[1]).ravel()
        jg = np.asarray(ca.densify(jac_g(z, par)[1]))
        out: np.ndarray = gf + jg.T @ lam_g
        return out

    hess = np.asarray(ca.densify(ca.external("nlp_hess_l", str(tr.library))(x, par, 1.0, lam_g)))
    hess = np.triu(hess) + np.triu(hess, 1).T if np.allclose(np.tril(hess, -1), 0) else hess
    fd = nd.Jacobian(lagrangian_gradient, step=1e-6)(x)
    np.testing.assert_allclose(hess, 0.5 * (fd + fd.T), rtol=1e-4, atol=1e-5)


@needs_compiler
def test_compiled_and_virtual_machine_solves_agree(
    cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    compiled, problem = _small_leg()
    monkeypatch.setenv("LOWOBS_NLP_COMPILE", "off")
    vm, _ = _small_leg()
    assert (compiled.evaluation, vm.evaluation) == ("compiled", "virtual machine")
    x0 = compiled.guess(problem.boundary, 20.0)
    a, b = compiled.solve(problem, x0), vm.solve(problem, x0)
    assert a.ipopt_status == b.ipopt_status == "Solve_Succeeded"
    assert a.cost == pytest.approx(b.cost, rel=1e-6)
    np.testing.assert_allclose(a.coefficients_north, b.coefficients_north, atol=1e-3)  # km


@needs_compiler
def test_a_library_is_compiled_once_and_found_again(cache: Path) -> None:
    first, _ = _small_leg()
    second, _ = _small_leg()
    assert (first.compiled.status, second.compiled.status) == ("compiled", "cached")
    assert first.library == second.library
    assert [p.suffix for p in cache.iterdir() if not p.name.startswith(".")] == [".so"]


@needs_compiler
def test_several_libraries_compile_at_once_and_each_solves_its_own_problem(cache: Path) -> None:
    # min (x - a - k)^2 + (y - 2 a)^2 s.t. x + y >= b, k = 0, 1, 2: three NLPs, the first of
    # them twice in the list (the second waits for the first's library and finds it).
    x, p = ca.MX.sym("x", 2), ca.MX.sym("p", 2)
    nlps = [
        ({"x": x, "p": p, "f": (x[0] - p[0] - k) ** 2 + (x[1] - 2 * p[0]) ** 2,
          "g": x[0] + x[1] - p[1]}, f"toy{k}")
        for k in range(3)
    ]  # fmt: skip
    outcomes = compile_nlps([*nlps, nlps[0]], jobs=2)
    assert [o.status for o in outcomes] == ["compiled", "compiled", "compiled", "cached"]
    assert outcomes[3].library == outcomes[0].library
    for k, outcome in enumerate(outcomes[:3]):
        assert outcome.library is not None and outcome.library.parent == cache
        quiet: dict[str, Any] = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False}
        solver = ca.nlpsol("toy", "ipopt", str(outcome.library), quiet)
        # a = 1, b = 6: the unconstrained optimum (1 + k, 2) breaks x + y >= 6; the nearest
        # point on the line is ((5 + k) / 2, (7 - k) / 2), so each library must be its own.
        solution = solver(x0=[0.0, 0.0], p=[1.0, 6.0], lbg=0.0, ubg=ca.inf)
        np.testing.assert_allclose(
            np.array(solution["x"]).ravel(), [(5 + k) / 2, (7 - k) / 2], atol=1e-6
        )
    assert [o.status for o in compile_nlps(nlps, jobs=2)] == ["cached"] * 3


@needs_compiler
def test_in_the_background_a_new_shape_is_solved_at_once_and_compiled_beside(cache: Path) -> None:
    t0 = time.perf_counter()
    with compiling_in_background():
        tr, problem = _small_leg()
        built_s = time.perf_counter() - t0
        assert tr.compiled.status == "compiling" and tr.library is None, tr.compiled
        assert tr.evaluation == "virtual machine"
        solved = tr.solve(problem, tr.guess(problem.boundary, 20.0))
        assert solved.ipopt_status == "Solve_Succeeded"
        pending = tr.compiled.pending
        assert pending is not None and pending.parent == cache
        deadline = time.monotonic() + 120.0
        while not pending.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
    compile_s = time.perf_counter() - t0
    assert pending.exists(), "the background compile never wrote its library"
    # The transcription was built without waiting for the compiler (which took the rest).
    assert built_s < 0.5 * compile_s, (built_s, compile_s)
    again, _ = _small_leg()
    assert again.compiled.status == "cached" and again.library == pending


@needs_compiler
def test_a_transcription_built_while_compiling_is_built_again_once_compiled(cache: Path) -> None:
    tr, _ = _small_leg()
    (library,) = cache.glob("*.so")
    library.unlink()  # as if never compiled
    clear_transcriptions()
    try:
        with compiling_in_background():
            first = transcription_for(tr.shape)
            assert first.compiled.status == "compiling" and transcription_for(tr.shape) is first
            deadline = time.monotonic() + 120.0
            while not library.exists() and time.monotonic() < deadline:
                time.sleep(0.1)
        second = transcription_for(tr.shape)
        assert second is not first and second.library == library
        assert transcription_for(tr.shape) is second
    finally:
        clear_transcriptions()


@pytest.mark.parametrize(
    ("compiler", "status"), [("/nonexistent/cc", "no compiler"), ("false", "failed: ")]
)
def test_without_a_working_compiler_the_virtual_machine_solves(
    cache: Path, monkeypatch: pytest.MonkeyPatch, compiler: str, status: str
) -> None:
    monkeypatch.setenv("CC", compiler)
    tr, problem = _small_leg()
    assert tr.compiled.status.startswith(status) and tr.library is None
    assert tr.evaluation == "virtual machine"
    assert tr.solve(problem, tr.guess(problem.boundary, 20.0)).ipopt_status == "Solve_Succeeded"
    assert not list(cache.glob("*.so"))


def test_the_setting_is_validated(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LOWOBS_NLP_COMPILE", "always")
    with pytest.raises(ValueError, match="LOWOBS_NLP_COMPILE: got 'always'"):
        compile_nlp({}, "x")


def test_the_shapes_a_leg_may_be_solved_in() -> None:
    fig9 = load_scenario("fig9")
    plain, repair = shapes_of(fig9, 4)
    assert (plain.n_radars, plain.temporal_events, plain.added_limit_points) == (4, 0, 0)
    assert repair == replace(plain, added_limit_points=fig9.solver.added_limit_points) != plain
    timed = fig9.model_copy(update={"temporal": fig9.temporal.model_copy(update={"enabled": True})})
    own, relaxed, own_repair, relaxed_repair = shapes_of(timed, 2)
    assert own.temporal_events > 0 and relaxed == replace(own, temporal_events=0)
    assert own_repair.added_limit_points == relaxed_repair.added_limit_points > 0
    # A pop-up: every count from one radar to one more than the scenario has, each both ways.
    assert [s.n_radars for s in popup_shapes(fig9)] == [1, 1, 2, 2, 3, 3, 4, 4]
