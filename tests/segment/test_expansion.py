"""Alpha-expansion with label costs (segment.expansion, Sec. 5.2)."""

from dataclasses import replace

import numpy as np
import pytest
from helpers.meshes import data_path
from helpers.segmentation import assert_valid, count_calls, no_memo, spot_problem

from segment.directions import DirectionOptions
from segment.energy import EnergyOptions, SegmentationProblem
from segment.expansion import ExpansionOptions, greedy_labels, run_expansion
from segment.facesets import FaceSetOptions, compute_face_sets
from segment.geometry import face_graph
from segment.segments import segment_mesh


def test_energy_never_rises(sphere):
    from pipeline.meshio import load_mesh

    m = load_mesh(data_path("cow.obj"))
    V, F = m.V_unit, m.F
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=40)))
    p = SegmentationProblem(V, F, face_graph(F), fs, EnergyOptions())
    rng = np.random.default_rng(1)
    init = greedy_labels(p, rng, jitter=0.5)
    r = run_expansion(p, init, rng, max_sweeps=3)
    keys = r.history
    assert len(keys) > 2
    for k0, k1 in zip(keys, keys[1:], strict=False):
        assert k1 < k0  # lexicographic (violations, energy): strictly down per accepted move
    assert r.energy.key()[0] == p.energy(r.labels).key()[0]
    assert r.energy.key()[1] == pytest.approx(p.energy(r.labels).key()[1])


def test_multilevel_sphere_two_pieces_and_monotone(sphere):
    """Multilevel: restart 0 (greedy start) finds the two hemispheres, restart 1
    (coarse clusters) is valid; every run's energy history never rises."""
    V, F = sphere
    fs = compute_face_sets(V, F, FaceSetOptions(sampling=DirectionOptions(budget=60)), rng=np.random.default_rng(0))
    seg = segment_mesh(V, F, fs, EnergyOptions(), ExpansionOptions(restarts=2, workers=1, strategy="multilevel"))
    assert seg.n_segments == 2 and seg.violations.count == 0
    assert_valid(F, fs, seg)


@pytest.mark.slow  # 4 s each
@pytest.mark.parametrize("strategy", ["flat", "multilevel"])
def test_screening_skips_only_rejected_moves(strategy):
    """Skipping the moves worth_trying rules out (new labels that can neither
    heal a violated edge nor take over a piece while the label cost exceeds
    the seam cost) gives bit for bit the labeling of trying every move, on
    spot with violations left, for both strategies; and it does skip."""
    from segment.expansion import State, minimize, worth_trying

    fs, p = spot_problem(60, 2)
    runs = {}
    for screen in (True, False):
        # whole-set moves: local moves exist only with the screen
        opts = ExpansionOptions(restarts=2, workers=1, seed=3, strategy=strategy, screen=screen, max_sweeps=4,
                                coarse_heal_limit=None, local_rings=None)
        runs[screen] = minimize(p, opts)
    for a, b in zip(runs[True].runs, runs[False].runs, strict=False):
        np.testing.assert_array_equal(a.labels, b.labels)
        assert a.energy.key() == b.energy.key()
    # the screen rules out most unused labels at the greedy start
    worth = worth_trying(p, State(p, greedy_labels(p)), None)
    assert worth.sum() < 0.8 * p.L


def test_heal_limit_caps_the_new_labels_tried():
    """heal_limit keeps at most that many unused healers per screen (the
    labels in use and takeovers always stay), and the run still returns a
    valid labeling whose energy recomputes."""
    from segment.expansion import State, minimize, worth_trying
    from segment.expansion.kernels import takeover_pairs

    fs, p = spot_problem(60, 2)
    st = State(p, greedy_labels(p))
    full = worth_trying(p, st, None)
    capped = worth_trying(p, st, None, heal_limit=3)
    used = st.count > 0
    takeover = np.zeros(p.L, dtype=bool)
    takeover[takeover_pairs(st.labels, np.ones(p.m, dtype=bool), st.count, p.face_indptr, p.face_labels)[0]] = True
    assert (capped <= full).all() and capped[used].all() and capped[takeover].all()
    assert (full & ~used & ~takeover).sum() > 3  # the cap binds here
    assert (capped & ~used & ~takeover).sum() == 3
    r = minimize(p, ExpansionOptions(restarts=1, workers=1, heal_limit=8, max_sweeps=3))
    assert p.energy(r.best.labels).key() == pytest.approx(r.best.energy.key())
    member, _ = p.lookup(np.arange(p.m), r.best.labels)
    assert member.all()


def test_auto_heal_limit_binds_only_on_large_meshes():
    """heal_limit="auto" tries every healer up to HEAL_ALL_FACES faces and
    AUTO_HEAL_LIMIT per screen beyond; a set limit is used as given. A spot
    problem solved with "auto" is the one solved with None."""
    from types import SimpleNamespace

    from segment.expansion import minimize
    from segment.expansion.options import AUTO_HEAL_LIMIT, HEAL_ALL_FACES

    auto = ExpansionOptions()
    assert auto.heal_limit == "auto"
    assert auto.heals(SimpleNamespace(m=HEAL_ALL_FACES)) is None
    assert auto.heals(SimpleNamespace(m=HEAL_ALL_FACES + 1)) == AUTO_HEAL_LIMIT
    assert ExpansionOptions(heal_limit=5).heals(SimpleNamespace(m=10 * HEAL_ALL_FACES)) == 5
    assert ExpansionOptions(heal_limit=None).heals(SimpleNamespace(m=10 * HEAL_ALL_FACES)) is None
    _, p = spot_problem(60, 2)
    a = minimize(p, ExpansionOptions(restarts=1, workers=1, max_sweeps=3))
    b = minimize(p, ExpansionOptions(restarts=1, workers=1, max_sweeps=3, heal_limit=None))
    np.testing.assert_array_equal(a.best.labels, b.best.labels)


@pytest.mark.parametrize("level", ["fine", "coarse"])
def test_move_caches_stay_exact(level):
    """The per-edge mark codes, hard count and seam cost that expansion moves
    update incrementally equal a fresh computation after every accepted move
    (soft and exact moves, with violations present), on spot's faces and on
    its clusters."""
    from segment.coarse import CoarseProblem, cluster_faces
    from segment.expansion import State, expansion_move

    fs, p = spot_problem(40, 1)
    if level == "coarse":
        p = CoarseProblem(p, cluster_faces(p, 24))
    st = State(p, greedy_labels(p))
    assert st.hard > 0
    rng = np.random.default_rng(0)
    accepted = 0
    for t, alpha in enumerate(rng.permutation(p.L)[:60]):
        if expansion_move(st, int(alpha), soft=10.0 if t < 30 else None):
            accepted += 1
            fresh = State(p, st.labels)
            np.testing.assert_array_equal(st.code, fresh.code)
            assert st.hard == fresh.hard
            assert st.seam == pytest.approx(fresh.seam, rel=1e-9, abs=1e-12)
        assert (st.amark == 0).all() and (st.node == -1).all()  # scratch restored
    assert accepted >= 2


def test_pair_split_reproduces_the_pair_term():
    """The graph form of a move's pair term gives E00, E01, E10, 0 on the four
    assignments with non-negative edge capacities, and a pair that is equally
    hard to cut either way gets no unaries (nothing for the cut to route)."""
    from segment.expansion.kernels import split_pair

    rng = np.random.default_rng(3)
    cases = [(0.0, 7.0, 7.0), (10.0, 1.0, 12.0), (10.0, 12.0, 1.0), (4.0, 2.0, 2.0), (0.0, 0.0, 0.0), (3.0, 0.0, 3.0)]
    for _ in range(500):
        e01, e10 = rng.exponential(5.0, 2) * (rng.random(2) < 0.8)
        cases.append((rng.random() * (e01 + e10), e01, e10))
    for e00, e01, e10 in cases:
        a, b, p, q = split_pair(e00, e01, e10)
        assert p >= -1e-9 and q >= -1e-9
        for xi in (0, 1):
            for xj in (0, 1):
                got = e00 + a * xi + b * xj + p * (1 - xi) * xj + q * xi * (1 - xj)
                want = {(0, 0): e00, (0, 1): e01, (1, 0): e10, (1, 1): 0.0}[xi, xj]
                assert got == pytest.approx(want, abs=1e-9)
    assert split_pair(0.0, 7.0, 7.0) == (0.0, 0.0, 7.0, 7.0)


def test_local_region_is_rings_within_the_set():
    """A local healing move offers alpha to exactly the faces of alpha's set
    within k dual rings of the seeds, walking only through the set (checked
    against ring growth with scipy on the set's induced graph), minus those
    already labelled alpha; its footprint is the seeds, the walked faces and
    their neighbours, each once."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    from segment.expansion import State
    from segment.expansion.kernels import local_region, scatter_alpha

    fs, p = spot_problem(20, 0)
    st = State(p, greedy_labels(p))
    alpha = int(np.argmax(np.diff(fs.members_indptr)))
    members = fs.faces_of(alpha)
    rng = np.random.default_rng(4)
    seeds = rng.choice(members, size=3, replace=False)
    scatter_alpha(fs.members_indptr, fs.members, fs.marked, alpha, st.amark, True)
    inset = np.zeros(p.m, dtype=bool)
    inset[members] = True
    keep = inset[p.ei] & inset[p.ej]
    A = sp.coo_matrix((np.ones(keep.sum()), (p.ei[keep], p.ej[keep])), shape=(p.m, p.m)).tocsr()
    hops = dijkstra(A, directed=False, unweighted=True, indices=seeds).min(axis=0)
    for rings in (0, 3, 10):
        got, foot = local_region(seeds, rings, p.fe_indptr, p.fe, p.ei, p.ej, st.amark, np.zeros(0, dtype=bool),
                                  st.labels, alpha, st.seen)
        want = np.flatnonzero((hops <= rings) & (st.labels != alpha))
        np.testing.assert_array_equal(got, want)
        # footprint: seeds, walked faces (labelled alpha too) and all their neighbours
        walked = hops <= rings
        near = walked.copy()
        near[p.ej[walked[p.ei]]] = True
        near[p.ei[walked[p.ej]]] = True
        near[seeds] = True
        np.testing.assert_array_equal(np.sort(foot), np.flatnonzero(near))
        assert not st.seen.any()
    assert len(want) > 20


def test_takeover_pairs_match_brute_force():
    """(label, piece) takeover pairs are exactly the pairs where the label's
    set holds every face of a used piece whose faces are all movable."""
    from segment.expansion import State
    from segment.expansion.kernels import takeover_pairs

    fs, p = spot_problem(40, 2)
    st = State(p, greedy_labels(p))
    rng = np.random.default_rng(0)
    for movable in (np.ones(p.m, dtype=bool), rng.random(p.m) < 0.97):
        lab, piece = takeover_pairs(st.labels, movable, st.count, p.face_indptr, p.face_labels)
        want = set()
        for u in np.flatnonzero(st.count):
            faces = np.flatnonzero(st.labels == u)
            if not movable[faces].all():
                continue
            for lb in range(p.L):
                if lb != u and np.isin(faces, fs.faces_of(lb)).all():
                    want.add((lb, int(u)))
        assert set(zip(lab.tolist(), piece.tolist(), strict=False)) == want
        assert len(want) > 0


@pytest.mark.parametrize("level", ["fine", "coarse"])
def test_local_moves_seed_whole_pieces_and_keep_energy_monotone(level):
    """With local moves, a label not in use that may take over a piece is
    seeded with every face of that piece, and a run stays monotone with an
    energy that recomputes and every label in its set (on faces and on
    clusters)."""
    from segment.coarse import CoarseProblem, cluster_faces
    from segment.expansion import State, screen_moves

    fs, p = spot_problem(40, 2)
    if level == "coarse":
        p = CoarseProblem(p, cluster_faces(p, 24))
    init = greedy_labels(p)
    st = State(p, init)
    scr = screen_moves(p, st, None, None, None, seeds=True)
    takers = np.flatnonzero(np.diff(scr.take_indptr) > 0)
    assert len(takers) > 0 and scr.local[takers].all() and not scr.local[st.count > 0].any()
    for lb in takers[:20]:
        seeds = set(scr.seeds_of(int(lb)).tolist())
        for u in scr.take_pieces[scr.take_indptr[lb] : scr.take_indptr[lb + 1]]:
            assert set(np.flatnonzero(st.labels == u).tolist()) <= seeds
    r = run_expansion(p, init, np.random.default_rng(1), max_sweeps=4, local_rings=2)
    assert len(r.history) > 2
    for k0, k1 in zip(r.history, r.history[1:], strict=False):
        assert k1 <= k0  # lexicographic (violations, energy): never rises
    assert r.history[-1] < r.history[0]
    assert p.energy(r.labels).key() == pytest.approx(r.energy.key())
    member, _ = p.lookup(np.arange(p.m), r.labels)
    assert member.all()


def test_rejected_move_memo_changes_nothing(monkeypatch):
    """Skipping a move whose movers, neighbourhood labels, vanishing labels
    and phase are unchanged since it was rejected (before any work: alpha's
    set and the fixed ends of its edges unchanged) gives bit for bit the
    result of building it again (flat, spot with violations, soft and exact
    phases)."""

    fs, p = spot_problem(40, 3)
    init = greedy_labels(p)
    built = count_calls(monkeypatch, "segment.expansion.move", "move_terms")
    a = run_expansion(p, init, np.random.default_rng(1), max_sweeps=6)
    n_memo = len(built)
    no_memo(monkeypatch)  # every move is built
    b = run_expansion(p, init, np.random.default_rng(1), max_sweeps=6)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.history == b.history
    assert n_memo < len(built) - n_memo  # the memo skipped building some moves


def test_local_move_memo_changes_nothing(monkeypatch):
    """A band refinement with local moves: skipping a local move before its
    region is walked (same seeds and phase, nothing in its footprint changed
    label or band, same vanishing labels) and skipping built moves gives bit
    for bit the run that builds every move; and the early skip happens."""

    fs, p = spot_problem(40, 3)
    init = greedy_labels(p, np.random.default_rng(4), 0.3)
    walks = count_calls(monkeypatch, "segment.expansion.move", "local_region")
    kw = {"band_rings": 2, "local_rings": 3, "local_min": 0, "local_heal": "all"}
    a = run_expansion(p, init, np.random.default_rng(1), max_sweeps=6, **kw)
    n_memo = len(walks)
    no_memo(monkeypatch)
    b = run_expansion(p, init, np.random.default_rng(1), max_sweeps=6, **kw)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.history == b.history
    assert 0 < n_memo < len(walks) - n_memo  # some local moves were skipped before walking


def test_local_move_memo_is_invalidated_by_its_footprint(monkeypatch):
    """A rejected local move is skipped unwalked while nothing changed; a
    label change or band flip on its footprint, other seeds or another phase
    make it walk again."""
    from segment.expansion import State, expansion_move, screen_moves

    fs, p = spot_problem(40, 3)
    st = State(p, greedy_labels(p))
    scr = screen_moves(p, st, None, None, None, seeds=True)
    walks = count_calls(monkeypatch, "segment.expansion.move", "local_region")
    alpha = next(int(a) for a in np.flatnonzero(scr.local)
                 if not expansion_move(st, int(a), None, seeds=scr.seeds_of(int(a)), rings=3))
    seeds, foot = scr.seeds_of(alpha), walks[-1][1]
    n = len(walks)
    assert not expansion_move(st, alpha, None, seeds=seeds, rings=3) and len(walks) == n  # skipped unwalked
    outside = np.setdiff1d(np.arange(p.m), foot)
    st.version += 1
    st.changed_at[outside[0]] = st.version  # a change elsewhere: still skipped
    assert not expansion_move(st, alpha, None, seeds=seeds, rings=3) and len(walks) == n
    st.version += 1
    st.changed_at[foot[len(foot) // 2]] = st.version  # a change on the footprint: walked again
    expansion_move(st, alpha, None, seeds=seeds, rings=3)
    assert len(walks) == n + 1
    expansion_move(st, alpha, 10.0, seeds=seeds, rings=3)  # another phase
    assert len(walks) == n + 2
    expansion_move(st, alpha, 10.0, seeds=seeds[: max(1, len(seeds) // 2)], rings=3)  # other seeds
    assert len(walks) == n + 3


def test_whole_set_move_memo_is_invalidated_by_its_set_and_ends(monkeypatch):
    """A rejected whole-set move is skipped unbuilt while nothing changed; a
    change on alpha's set (a label or the band, which decide its movers) or
    on a fixed end of its edges makes it build again, a change elsewhere
    does not."""
    from segment.expansion import State, expansion_move

    fs, p = spot_problem(40, 3)
    st = State(p, greedy_labels(p))
    built = count_calls(monkeypatch, "segment.expansion.move", "incident_edges")
    alpha = next(int(a) for a in np.flatnonzero(st.count == 0) if not expansion_move(st, int(a), None))
    n = len(built)
    e = built[-1]
    whole = fs.faces_of(alpha)
    ends = np.setdiff1d(np.r_[p.ei[e], p.ej[e]], whole)
    elsewhere = np.setdiff1d(np.arange(p.m), np.r_[whole, ends])
    assert len(ends) and len(elsewhere)
    assert not expansion_move(st, alpha, None) and len(built) == n  # skipped unbuilt
    for faces, rebuilt in ((elsewhere, False), (whole, True), (ends, True)):
        st.version += 1
        st.changed_at[faces[len(faces) // 2]] = st.version
        expansion_move(st, alpha, None)
        assert len(built) == n + rebuilt
        n = len(built)


def test_local_heal_first_tries_healers_in_the_first_phase_only(monkeypatch):
    """local_heal="first": after the first phase, every local move tried may
    take over a piece (pure healers are skipped); "all" tries pure healers
    later too. Both runs are monotone in the exact phase and valid."""
    import segment.expansion.run as ex

    fs, p = spot_problem(40, 3)
    init = greedy_labels(p, np.random.default_rng(4), 0.3)
    tried = []
    move, screen = ex.expansion_move, ex.screen_moves
    last = {}

    def spy_screen(*args, **kw):
        last["scr"] = screen(*args, **kw)
        return last["scr"]

    def spy_move(state, alpha, soft=None, *args, seeds=None, **kw):
        if seeds is not None:
            tried.append((soft, last["scr"].takes(alpha)))
        return move(state, alpha, soft, *args, seeds=seeds, **kw)

    monkeypatch.setattr(ex, "screen_moves", spy_screen)
    monkeypatch.setattr(ex, "expansion_move", spy_move)
    runs = {}
    for mode in ("first", "all"):
        tried.clear()
        r = run_expansion(p, init, np.random.default_rng(1), max_sweeps=4, band_rings=2, local_rings=3, local_min=0,
                          local_heal=mode)
        first_soft = tried[0][0]
        runs[mode] = [t for t in tried if t[0] != first_soft]
        assert p.energy(r.labels).key() == pytest.approx(r.energy.key())
        member, _ = p.lookup(np.arange(p.m), r.labels)
        assert member.all()
    assert all(take for _, take in runs["first"])
    assert any(not take for _, take in runs["all"]) and len(runs["first"]) < len(runs["all"])


def test_multilevel_refines_the_best_starts_only():
    """Multilevel with refine=1: of three starts (fine greedy cover, two coarse
    levels) only the one of lowest exact energy is refined; the others are
    returned as they started, and refinement never makes a start worse. The
    result is the same in one process and in two workers."""
    from segment.expansion import coarse_problem, minimize, multilevel_start

    fs, p = spot_problem(40, 2)
    opts = ExpansionOptions(restarts=3, workers=1, seed=5, strategy="multilevel", refine=1)
    coarse = coarse_problem(p)
    starts = [multilevel_start(p, opts, np.random.default_rng([opts.seed, r]), r, coarse=coarse) for r in range(3)]
    best_start = min(range(3), key=lambda r: (starts[r].energy.key(), r))
    res = minimize(p, opts)
    assert [r.refined for r in res.runs] == [r == best_start for r in range(3)]
    for r, run in enumerate(res.runs):
        if not run.refined:
            np.testing.assert_array_equal(run.labels, starts[r].labels)
            assert run.energy == starts[r].energy
        else:
            assert run.energy.key() <= starts[r].energy.key()
        assert run.energy.key()[0] == p.energy(run.labels).key()[0]
    assert res.best.energy.key() == min(r.energy.key() for r in res.runs)
    two = minimize(p, ExpansionOptions(restarts=3, workers=2, seed=5, strategy="multilevel", refine=1))
    # the starts run coarse ones first; the runs still come in restart order
    assert [r.restart for r in res.runs] == [r.restart for r in two.runs] == [0, 1, 2]
    for a, b in zip(res.runs, two.runs, strict=True):
        np.testing.assert_array_equal(a.labels, b.labels)


def test_a_flat_warm_start_runs_the_refined_restarts_on_the_pool():
    """From a labeling (a previous job's, a repair round's), a flat problem runs
    ``refine`` restarts, not all, each from that labeling; the result is the
    same on two workers as in-process, and no worse than the start."""
    from segment.expansion import minimize

    fs, p = spot_problem(60, 2)
    assert ExpansionOptions().resolve(p) == "flat"
    start = greedy_labels(p, np.random.default_rng(0), jitter=0.5)
    opts = ExpansionOptions(restarts=4, refine=2, seed=1, max_sweeps=1)
    one = minimize(p, replace(opts, workers=1), labels0=start)
    two = minimize(p, replace(opts, workers=2), labels0=start)
    assert [r.restart for r in one.runs] == [0, 1]
    for a, b in zip(one.runs, two.runs, strict=True):
        np.testing.assert_array_equal(a.labels, b.labels)
    assert one.best.energy.key() <= p.energy(start).key()


def test_pool_size_runs_three_starts_side_by_side_on_two_cores():
    from segment.expansion.driver import pool_size, restart_processes

    assert pool_size(3, 2) == 3  # 1.5 rounds of work instead of 2
    assert pool_size(2, 2) == pool_size(4, 2) == pool_size(7, 2) == 2  # even rounds, or no faster
    assert pool_size(1, 2) == 2 and pool_size(5, 1) == 1
    assert pool_size(5, 4) == 5 and pool_size(9, 4) == 5  # 2.5 rounds of work, not 3
    assert restart_processes(4, 2) == 3 and restart_processes(2, 2) == 2


def test_four_multilevel_restarts_on_three_processes_match_one():
    """Restarts 1-3 start side by side in three processes on two workers
    (:func:`pool_size`); every run is the one a single process makes."""
    from segment.expansion import minimize

    fs, p = spot_problem(40, 2)
    opts = ExpansionOptions(restarts=4, refine=2, seed=2, strategy="multilevel", max_sweeps=3)
    one, two = minimize(p, replace(opts, workers=1)), minimize(p, replace(opts, workers=2))
    assert [r.refined for r in one.runs] == [r.refined for r in two.runs] and sum(r.refined for r in one.runs) == 2
    for a, b in zip(one.runs, two.runs, strict=True):
        np.testing.assert_array_equal(a.labels, b.labels)
        assert a.energy == b.energy
