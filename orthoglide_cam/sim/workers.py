"""The union of the sweeps and its cut from the stock: the sweeps of a chunk unioned by a tree of
small evaluated ``Manifold.batch_boolean`` batches (``union_tree``), chunks in worker processes
(``python -m orthoglide_cam.sim.workers --union-worker``), their results back as exact float64
meshes (``from_arrays``) and subtracted from the stock in one batch (``subtract_unions``). A
3-axis chunk is hulls of tool points along paths (``union_chunk``), a table machine's is hulls of
point sets (``union_hulls``).
"""
from __future__ import annotations

import numpy as np

from ..errors import OrthoglideError
from ..processes import cleaning_up, peak_rss_mb
from .solids import hull_of

UNION_FAN_IN = 4              # solids per batch in the union tree (bench: 3-4 best on bear.nc)


def box_manifold(lo, hi):
    """The box [lo, hi] (mm) as a manifold3d solid."""
    import manifold3d as mf
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return mf.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def union_tree(solids, fan_in: int = UNION_FAN_IN):
    """Union of a chronological list of solids by a tree of small batches, each level evaluated
    before the next: neighbours in time are neighbours in space, so their overlaps vanish early
    and the higher levels handle smaller meshes (about 15 % less CPU on bear.nc than one
    ``batch_boolean`` over the chunk, whose size-ordered reduction pairs far-apart sweeps)."""
    import manifold3d as mf
    while len(solids) > 1:
        solids = [mf.Manifold.batch_boolean(solids[i:i + fan_in], mf.OpType.Add)
                  if len(solids) - i > 1 else solids[i] for i in range(0, len(solids), fan_in)]
        for s in solids:
            s.status()                  # evaluate now: a lazy tree would be flattened again
    return solids[0]


def union_chunk(job):
    """Worker: union of the hulls of one chunk of sweeps, clipped to (a margin around) the stock.
    Returns float64 vertices and triangles so the exact result crosses the process boundary."""
    paths, offsets, tool_points, tool_of, clip_lo, clip_hi = job
    hulls = []
    for k in range(len(offsets) - 1):
        hulls.append(hull_of(tool_points[tool_of[k]], paths[offsets[k]:offsets[k + 1]]))
    u = union_tree(hulls)
    u = u ^ box_manifold(clip_lo, clip_hi)
    m = u.to_mesh64()
    return np.array(m.vert_properties, dtype=np.float64), np.array(m.tri_verts, dtype=np.uint64)


def union_hulls(job):
    """Worker: ``union_chunk`` for hulls given as point sets (``points[offsets[k]:offsets[k+1]]``
    each: the part-frame sweep pieces of a table machine, ``table``)."""
    points, offsets, clip_lo, clip_hi = job
    import manifold3d as mf
    u = union_tree([mf.Manifold.hull_points(points[offsets[k]:offsets[k + 1]]) for k in range(len(offsets) - 1)])
    u = u ^ box_manifold(clip_lo, clip_hi)
    m = u.to_mesh64()
    return np.array(m.vert_properties, dtype=np.float64), np.array(m.tri_verts, dtype=np.uint64)


def subtract_pieces(job):
    """Worker: a solid minus pieces, each given as float64 vertices and triangles
    (``from_arrays``), in one batch; the result as arrays too."""
    (verts, tris), pieces = job
    import manifold3d as mf
    solid = from_arrays(verts, tris)
    part = mf.Manifold.batch_boolean([solid] + [from_arrays(*p) for p in pieces], mf.OpType.Subtract) \
        if pieces else solid
    m = part.to_mesh64()
    return np.array(m.vert_properties, dtype=np.float64), np.array(m.tri_verts, dtype=np.uint64)


SIMPLIFY_FIRST_MM = 0.01     # the first simplification's tolerance, doubled at each step after it
SIMPLIFY_LAST_MM = 5.0       # ... up to this


def simplify_chain(chain: list, max_triangles: int) -> list:
    """``chain`` [(bound mm, solid), ...] (the solid first, at 0) extended by manifold3d's
    ``simplify`` at 0.01, 0.02, 0.04 ... mm, each applied to the step before, until its last
    solid has at most ``max_triangles`` (or the tolerance passes ``SIMPLIFY_LAST_MM``); each
    step's bound is the sum of the tolerances so far. The report's view and picture share it.
    The chain's first solid is one built from its arrays (``from_arrays``), as a worker receives
    it: then the steps here and in a worker (``Simplifying``) are the same."""
    err, solid = chain[-1]
    tol = SIMPLIFY_FIRST_MM * 2 ** (len(chain) - 1)
    while solid.num_tri() > max_triangles and tol <= SIMPLIFY_LAST_MM:
        # each step rebuilt from its arrays, as a worker's step arrives (manifold3d orders a
        # solid it builds from a mesh its own way, and the next step starts from that order):
        # the same steps here and in a worker (``Simplifying``)
        solid = from_arrays(*mesh_arrays(solid.simplify(tol)))
        err += tol
        chain.append((err, solid))
        tol *= 2.0
    return chain


def simplify_part(job):
    """Worker: ``simplify_chain`` of a solid given as arrays (``from_arrays``): its steps as
    (bound, vertices, triangles)."""
    (verts, tris), max_triangles = job
    chain = simplify_chain([(0.0, from_arrays(verts, tris))], max_triangles)
    return [(err, *mesh_arrays(solid)) for err, solid in chain[1:]]


class Simplifying:
    """``simplify_chain`` of a solid in a worker process, started now, taken later (``steps``):
    the report draws its other figures meanwhile (the 60k-motion relief's part: 7 s of
    simplifications of 11 s of report). A worker's result is what this process would compute:
    the worker starts from the solid built from its arrays and ``simplify_chain`` rebuilds each
    step, as they cross the pipe. ``peak_mb``: the worker's peak resident set."""

    def __init__(self, solid, max_triangles: int):
        import threading
        self.peak_mb, self._steps = 0.0, None
        job = (mesh_arrays(solid), int(max_triangles))

        def run():
            try:
                with _WorkerPool(1) as pool:
                    [self._steps] = list(pool.map(simplify_part, [job]))
                    self.peak_mb = pool.peak_mb
            except Exception:       # a worker that failed: no steps, the caller simplifies itself
                pass
        self._thread = threading.Thread(target=run, name="simplify", daemon=True)
        self._thread.start()

    def steps(self) -> list:
        """The steps [(bound, solid), ...] after the solid itself; [] if the worker failed."""
        self._thread.join()
        if self._steps is None:
            return []
        return [(err, from_arrays(v, t)) for err, v, t in self._steps]


def mesh_arrays(solid):
    """A manifold3d solid as float64 vertices and triangles (exact: ``from_arrays`` inverts it)."""
    m = solid.to_mesh64()
    return np.array(m.vert_properties, dtype=np.float64), np.array(m.tri_verts, dtype=np.uint64)


class _WorkerPool:
    """Worker processes started as ``python -m orthoglide_cam.sim.workers --union-worker`` (not fork:
    manifold's thread pool does not survive a fork; not multiprocessing spawn: it re-runs the
    caller's main script). Jobs and results travel pickled over the pipes; one driver thread per
    worker keeps both busy while the main thread collects results in order. The workers are in a
    process group of their own (the terminal's Ctrl-C goes to the command, which stops them) and
    die with the process that started them (``processes.die_with_parent``)."""

    def __init__(self, n: int):
        import os
        import subprocess
        import sys
        self.peak_mb = 0.0
        self.procs = []
        try:
            for _ in range(n):
                self.procs.append(subprocess.Popen(
                    [sys.executable, "-m", "orthoglide_cam.sim.workers", "--union-worker", "--parent", str(os.getpid())],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, process_group=0))
        except BaseException:
            self._kill()
            raise

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:       # an error or an interrupt: no result is wanted any more
            self._kill()
            return False
        for p in self.procs:
            try:
                p.stdin.close()
            except OSError:
                pass
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except Exception:
                p.kill()
                p.wait()
        return False

    def _kill(self):
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()
            for f in (p.stdin, p.stdout):
                try:
                    f.close()
                except OSError:
                    pass

    def _call(self, proc, fn, job):
        import pickle
        data = pickle.dumps((fn.__name__, job), protocol=pickle.HIGHEST_PROTOCOL)
        proc.stdin.write(len(data).to_bytes(8, "little") + data)
        proc.stdin.flush()
        head = proc.stdout.read(8)
        if len(head) < 8:
            raise OrthoglideError("a stock simulation worker process died")
        ok, value, peak_mb = pickle.loads(proc.stdout.read(int.from_bytes(head, "little")))
        self.peak_mb = max(self.peak_mb, peak_mb)
        if not ok:
            raise OrthoglideError(f"stock simulation worker failed: {value}")
        return value

    def map(self, fn, jobs):
        import queue
        from concurrent.futures import ThreadPoolExecutor
        free = queue.Queue()
        for p in self.procs:
            free.put(p)

        def run(job):
            p = free.get()
            try:
                return self._call(p, fn, job)
            finally:
                free.put(p)
        with ThreadPoolExecutor(max_workers=len(self.procs)) as ex:
            try:
                yield from ex.map(run, jobs)
            except BaseException as e:
                # the driver threads wait on the workers' pipes: end the workers first, or
                # leaving this block would wait for the chunks they are computing
                cleaning_up(e)
                self._kill()
                raise


def _worker_main(parent_pid: int | None = None):
    import pickle
    import signal
    import sys
    from ..processes import die_with_parent
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the parent decides; it kills us when needed
    fns = {"union_chunk": union_chunk, "union_hulls": union_hulls, "subtract_pieces": subtract_pieces,
           "simplify_part": simplify_part}
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    while True:
        head = inp.read(8)
        if len(head) < 8:
            return
        name, job = pickle.loads(inp.read(int.from_bytes(head, "little")))
        try:
            res = (True, fns[name](job), peak_rss_mb())
        except Exception as e:  # sent back to the parent, which raises it with context
            res = (False, f"{type(e).__name__}: {e}", peak_rss_mb())
        data = pickle.dumps(res, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            out.write(len(data).to_bytes(8, "little") + data)
            out.flush()
        except BrokenPipeError:          # the parent went away (Ctrl-C): nothing to report to
            return


def from_arrays(verts, tris):
    """The solid of a worker's result: float64 vertices (V, >= 3) and triangles (T, 3), exact."""
    import manifold3d as mf
    if len(tris) == 0:
        return mf.Manifold()
    return mf.Manifold(mf.Mesh64(vert_properties=np.array(verts[:, :3], dtype=np.float64, order="C"),
                                 tri_verts=np.array(tris, dtype=np.uint64, order="C")))


def subtract_unions(solid, union, jobs, workers: int, progress=None):
    """``solid`` minus the union each job's sweeps make (``union``: ``union_chunk`` or
    ``union_hulls``), with ``progress(done, len(jobs) + 1)`` after each. With ``workers`` > 1 the
    jobs and the subtraction run in up to that many processes and the main thread only waits on
    them, so Ctrl-C and SIGTERM end the run at once (a boolean as long as a whole 5-axis removal,
    run in the main thread, held the signal for minutes); else here. Returns (the part, the
    largest resident set of a worker process in MB, 0 when none ran)."""
    import manifold3d as mf
    pieces = []
    worker_peak_mb = 0.0
    if jobs:
        if workers > 1:
            with _WorkerPool(min(workers, len(jobs))) as pool:
                for i, r in enumerate(pool.map(union, jobs)):
                    pieces.append(r)
                    if progress:
                        progress(i + 1, len(jobs) + 1)
                [result] = list(pool.map(subtract_pieces, [(mesh_arrays(solid), pieces)]))
                part = from_arrays(*result)
                worker_peak_mb = pool.peak_mb
            return part, worker_peak_mb
        else:
            for i, job in enumerate(jobs):
                pieces.append(from_arrays(*union(job)))
                if progress:
                    progress(i + 1, len(jobs) + 1)
    part = mf.Manifold.batch_boolean([solid] + pieces, mf.OpType.Subtract) if pieces else solid
    return part, worker_peak_mb


if __name__ == "__main__":
    import sys as _sys
    if "--union-worker" in _sys.argv:
        _args = _sys.argv[1:]
        _worker_main(int(_args[_args.index("--parent") + 1]) if "--parent" in _args else None)
