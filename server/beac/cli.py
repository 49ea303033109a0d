"""``beac``: the command line of the BEAC console.

``beac patches`` lists the patches; ``beac run PATCH`` runs one and prints its
metrics (``--json`` for one JSON object); ``beac report PATCH --out F.pdf``
writes its report and ``beac plot PATCH --figure P_E-x --out F.png`` one
figure; ``beac scale PATCH`` chooses its scale factors (Appendix IV's worksheet).
Errors print one line that says
what to fix and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .engine.errors import BeacError


def _assignments(items: Sequence[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise BeacError(f"--set takes NAME=VALUE, got {item!r}", field="--set")
        name, value = item.split("=", 1)
        name = name.strip()
        if not name:
            raise BeacError(f"--set takes NAME=VALUE, got {item!r}", field="--set")
        out[name] = value.strip()
    return out


def cmd_patches(args: argparse.Namespace) -> int:
    from .engine.patch import list_patches
    patches = list_patches(include_parts=args.parts)
    if args.json:
        print(json.dumps([{"id": p.id, "title": p.title, "figure": p.figure, "group": p.group,
                           "kind": p.kind} for p in patches], indent=2))
        return 0
    width = max((len(p.id) for p in patches), default=10)
    for p in patches:
        fig = (f"Fig. {p.figure}" if p.figure and p.figure[0].isdigit()
               else p.figure or "")               # the fixes of the Conclusions
        print(f"{p.id:<{width}}  {fig:<14} {p.title}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    result = _run_from_args(args)
    data = result.to_json()
    if args.json:
        print(json.dumps(data, indent=2, default=str))
    else:
        print(f"{data['title']} ({data['patch']}): {data['status']} at t = "
              f"{data['until_computer_s']:g} s computer time ({data['until_real_s']:g} s real)")
        if data["message"]:
            print(f"  {data['message']}")
        for name, v in data["final"]["channels"].items():
            print(f"  {name:>12} = {v['value'] + 0.0:.6g} {v['unit']}")   # no -0
        for name, v in data["metrics"].items():
            print(f"  metric {name}: {json.dumps(v, default=str)}")
        if data["lamps"]:
            lit = ", ".join(f"{k} at {v:.4g} s" for k, v in data["lamps"].items())
            print(f"  overload lamps lit (computer time): {lit}")
        over = data["metrics"].get("overloads_in_cycles")
        if over:
            amps = ", ".join(f"{k} ({v['peak_v']:g} V{', clipped' if v['clipped'] else ''})"
                             for k, v in over.items())
            print(f"  overloaded in the cycles analysed: {amps}: the figures are the "
                  "computer's, not the machine's (rescale with 'beac scale')")
    return 0 if data["status"] == "ok" else 1


def _run_from_args(args: argparse.Namespace) -> Any:
    """The run that ``beac run``, ``report`` and ``plot`` describe with their options."""
    from .analysis.runs import run_patch
    assignments: dict[str, Any] = _assignments(args.set or [])
    if args.errors is not None:
        assignments["errors"] = args.errors
    return run_patch(args.patch, assignments, until=args.until, until_real=args.until_real,
                     sample_dt=getattr(args, "sample_dt", None), rtol=args.rtol)


def _output(path: str, allowed: tuple[str, ...]) -> tuple[Path, str]:
    out = Path(path)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in allowed:
        raise BeacError(f"--out {path!r}: the file name must end in "
                        + " or ".join(f".{a}" for a in allowed), field="--out")
    if not out.parent.exists():
        raise BeacError(f"--out {path!r}: directory {str(out.parent)!r} does not exist",
                        field="--out")
    return out, fmt


def cmd_report(args: argparse.Namespace) -> int:
    from .report import document
    out, fmt = _output(args.out, ("html", "pdf"))
    result = _run_from_args(args)
    rep = document.build(result, reference=not args.no_reference, fit=not args.no_fit)
    if fmt == "html":
        out.write_text(document.to_html(rep), encoding="utf-8")
    else:
        out.write_bytes(document.to_pdf(rep))
    print(f"beac: wrote {out} ({out.stat().st_size // 1024} KiB): {rep.title}, "
          f"{len(rep.figures)} figures, {len(rep.appendix)} Appendix V items")
    return 0 if result.chunk.status == "ok" else 1


def cmd_plot(args: argparse.Namespace) -> int:
    from .report.figures import run_figure, run_figure_names
    from .report.render import renderer
    out, fmt = _output(args.out, ("png", "svg", "pdf", "html"))
    result = _run_from_args(args)
    try:
        fig = run_figure(result, args.figure)
    except KeyError:
        raise BeacError(f"no figure {args.figure!r}: use 'recorder' or Y-X of two channels "
                        f"({', '.join(result.machine.channels)}), e.g. "
                        f"{', '.join(run_figure_names(result))}", field="--figure") from None
    if fmt == "html":
        out.write_text(fig.to_html(include_plotlyjs=True), encoding="utf-8")
    else:
        out.write_bytes(renderer().figure(fig, fmt))
    print(f"beac: wrote {out}")
    return 0


def _headroom(text: str) -> float:
    """``40V``, ``40 V`` or ``40``: volts."""
    t = text.strip().lower().removesuffix("v").strip()
    try:
        v = float(t)
    except ValueError:
        raise BeacError(f"--headroom takes volts, e.g. 40V; got {text!r}",
                        field="--headroom") from None
    return v


def cmd_scale(args: argparse.Namespace) -> int:
    from .analysis import autoscale
    from .engine.patch import load_patch
    out = _output(args.out, ("toml",))[0] if args.out else None
    patch = load_patch(args.patch)
    path = Path(args.patch) if args.patch.endswith(".toml") else None
    s = autoscale.choose(patch, _assignments(args.set or []), until=args.until,
                         until_real=args.until_real, headroom_v=_headroom(args.headroom))
    if args.json:
        print(json.dumps(s.to_json(), indent=2, default=str))
    else:
        print(autoscale.worksheet(s))
    if out is not None:
        out.write_text(autoscale.rewrite_patch(patch, s, path), encoding="utf-8")
        print(f"beac: wrote {out} (run it with 'beac run {out}')", file=sys.stderr)
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    from .analysis import fit
    targets = dict(fit.parse_target(t) for t in args.target or [])
    vary = dict(fit.parse_vary(v) for v in args.vary or [])
    r = fit.fit(args.patch, targets, vary, settings=_assignments(args.set or []),
                until=args.until, until_real=args.until_real, rtol=args.rtol,
                autoscale=not args.no_autoscale, max_evaluations=args.max_runs)
    if args.json:
        print(json.dumps(r.to_json(), indent=2, default=str))
    else:
        print(fit.summary(r))
    return 0


def _progress(done: int, total: int, t0: float, final: bool = False) -> None:
    import time
    rate = done / max(time.monotonic() - t0, 1e-9)
    eta = (total - done) / rate if rate > 0 else float("inf")
    width = 30
    fill = int(width * done / max(total, 1))
    line = (f"[{'#' * fill}{'.' * (width - fill)}] {done}/{total} points, "
            f"{rate:.1f} points/s" + ("" if final or not done else f", {eta:.0f} s to go"))
    if sys.stderr.isatty():
        print("\r" + line, end="\n" if final else "", file=sys.stderr, flush=True)
    else:
        print(line, file=sys.stderr, flush=True)


def cmd_sweep(args: argparse.Namespace) -> int:
    import tempfile
    import time

    from .jobs import tables
    from .jobs.service import JobService
    from .jobs.spec import Limits, SweepRequest, parse_grid_option
    from .jobs.store import FINAL
    if not args.grid:
        raise BeacError("give at least one --grid NAME=START:STOP:COUNT", field="--grid")
    grid = dict(parse_grid_option(g) for g in args.grid)
    out = _output(args.out, ("csv",))[0] if args.out else None
    plot = _output(args.plot, ("png", "svg", "pdf"))[0] if args.plot else None
    text = None
    if args.patch.endswith(".toml"):
        try:
            text = Path(args.patch).read_text(encoding="utf-8")
        except OSError as exc:
            raise BeacError(f"cannot read patch file {args.patch!r}: {exc.strerror}",
                            field="patch") from None
    req = SweepRequest(patch=None if text is not None else args.patch, patch_text=text,
                       settings=_assignments(args.set or []), until=args.until,
                       until_real=args.until_real, grid=grid, rtol=args.rtol,
                       autoscale=True if args.autoscale else None)
    if not args.dask and not _kernel_cached():
        # compile once here: the local workers then load it from the cache, rather than
        # each compiling its own copy at the same time
        from .jobs.points import warm
        warm()
    tmp = None if args.store else tempfile.TemporaryDirectory(prefix="beac-sweep-")
    store_dir = args.store or (tmp.name if tmp else "")
    svc = JobService(store_dir, Limits(args.max_points, 1e6, 10**9), max_active=1_000_000,
                     workers=args.workers, dask=args.dask)
    try:
        _ = svc.runner.executor          # start the workers (or reach Dask) before queuing
        job, _ = svc.submit(req)
        jid, total = job["id"], job["n_points"]
        t0 = time.monotonic()
        last = -1.0
        while True:
            job = svc.store.get(jid) or job
            done = job["n_done"] + job["n_failed"]
            if job["status"] in FINAL:
                break
            if time.monotonic() - last >= (0.25 if sys.stderr.isatty() else 5.0):
                _progress(done, total, t0)
                last = time.monotonic()
            time.sleep(0.05)
        _progress(done, total, t0, final=True)
        pts = svc.store.points(jid)
        cols, rows = tables.rows(job, pts)
        text = tables.to_csv(cols, rows)
        if out is not None:
            out.write_text(text, encoding="utf-8")
            print(f"beac: wrote {out} ({len(rows)} points)", file=sys.stderr)
        elif not args.json:
            sys.stdout.write(text)
        if plot is not None:
            from .report.render import renderer
            plot.write_bytes(renderer().figure(tables.map_figure(job, pts), plot.suffix[1:]))
            print(f"beac: wrote {plot}", file=sys.stderr)
        names = list(grid)
        summary = tables.steady_ranges(job, pts, names[0])
        if args.json:
            print(json.dumps({"id": jid, "columns": cols, "table": rows,
                              "steady_ranges": summary}, indent=2, default=str))
        else:
            unit = tables.units(job, pts).get(names[0], "")
            print(f"beac: steady range of {names[0]}" + (f" [{unit}]" if unit else "") + ":",
                  file=sys.stderr)
            for r in summary:
                key = ", ".join(f"{n} = {r[n]:g}" for n in names[1:])
                lo, hi = r[f"{names[0]}_steady_min"], r[f"{names[0]}_steady_max"]
                rng = "none" if lo is None else f"{lo:g} to {hi:g}"
                print(f"  {key + ': ' if key else ''}{rng} ({r['steady_points']} of "
                      f"{r['points']} points steady)", file=sys.stderr)
        failed = sum(1 for p in pts if p["status"] == "failed")
        if failed:
            print(f"beac: {failed} points failed (see the 'error' column)", file=sys.stderr)
        return 0 if not failed else 1
    finally:
        svc.close()
        if tmp is not None:
            tmp.cleanup()


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from .api.app import create_app
    from .api.connections import guarded_http
    from .api.settings import ServerSettings
    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    cfg = ServerSettings(**overrides)
    print(f"beac: the console at http://{cfg.host}:{cfg.port}/ ; the job store in "
          f"{Path(cfg.store_dir).expanduser()} (BEAC_STORE_DIR)", file=sys.stderr, flush=True)
    # float32 sample frames do not compress: per-message deflate would only burn CPU
    # a websocket message larger than the largest control is refused by uvicorn (1009)
    # before it is held in memory
    # a connection must send each request's headers in time and in at most 64 KiB, and one
    # address may hold so many connections (see beac.api.connections)
    uvicorn.run(create_app(cfg), host=cfg.host, port=cfg.port, log_level="info",
                http=guarded_http(cfg.http_header_timeout_s,
                                  cfg.max_http_connections_per_address),
                ws_per_message_deflate=False, ws_max_size=4 * cfg.max_message_bytes,
                timeout_graceful_shutdown=5)
    return 0


def _duration_options(p: argparse.ArgumentParser, what: str) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--until", type=float, metavar="SECONDS", help=f"computer time {what}")
    g.add_argument("--until-real", type=float, metavar="SECONDS",
                   help=f"the real machine's time {what} (computer time / alpha_t)")
    p.add_argument("--rtol", type=float, help="solver tolerance, also atol (default: the "
                                              "patch's [run] rtol)")


def _run_options(p: argparse.ArgumentParser) -> None:
    """The options of one run, as ``_run_from_args`` reads them (run, report, plot)."""
    p.add_argument("patch", help="a patch id (see 'beac patches') or a path to a .toml file")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a pot (P14.1=0.654), a parameter with units "
                        "(fuel_energy='44000 ft*lbf') or a hardware error (M2.gain_pn=0.01, "
                        "M2.errors=on); repeatable")
    _duration_options(p, "to run")
    p.add_argument("--errors", choices=["on", "off"], help="switch every hardware error")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="beac", description="The BEAC console: a virtual Boeing "
                                 "Electronic Analog Computer.")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("patches", help="list the patches")
    p.add_argument("--parts", action="store_true", help="also list the sub-circuits")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_patches)
    r = sub.add_parser("run", help="run a patch and print its metrics")
    _run_options(r)
    r.add_argument("--sample-dt", type=float, help="sample interval, computer seconds")
    r.add_argument("--json", action="store_true", help="print one JSON object")
    r.set_defaults(func=cmd_run)
    for name, helptext in (("report", "run a patch and write its report (HTML or PDF)"),
                           ("plot", "run a patch and write one figure (PNG, SVG, PDF, HTML)")):
        q = sub.add_parser(name, help=helptext)
        _run_options(q)
        q.add_argument("--out", required=True, metavar="FILE",
                       help="FILE.html or FILE.pdf" if name == "report"
                       else "FILE.png, .svg, .pdf or .html")
        if name == "report":
            q.add_argument("--no-reference", action="store_true",
                           help="leave out the digital reference column")
            q.add_argument("--no-fit", action="store_true",
                           help="leave out the settings fitted to section 16 (beac fit, "
                                "about 40 runs)")
            q.set_defaults(func=cmd_report)
        else:
            q.add_argument("--figure", default="recorder",
                           help="'recorder' or Y-X of two channels, e.g. P_E-x (default "
                                "recorder)")
            q.set_defaults(func=cmd_plot)
    w = sub.add_parser("sweep", help="run a patch over a grid of settings and classify each "
                                     "point")
    w.add_argument("patch", help="a patch id or a path to a .toml file")
    w.add_argument("--grid", action="append", metavar="NAME=START:STOP:COUNT[:log]",
                   help="a swept pot or parameter (in the patch's unit), ends included; "
                        "repeatable: the grid is their product")
    w.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a fixed setting for every point; repeatable")
    _duration_options(w, "per point")
    w.add_argument("--out", metavar="FILE.csv", help="write the table here (default: stdout)")
    w.add_argument("--plot", metavar="FILE.png", help="write the map (.png, .svg or .pdf)")
    w.add_argument("--dask", metavar="ADDRESS", help="run the points on this Dask scheduler")
    w.add_argument("--workers", type=int, help="local worker processes (default: one per "
                                               "core)")
    w.add_argument("--store", metavar="DIR", help="keep the job store here (default: a "
                                                  "temporary directory)")
    w.add_argument("--max-points", type=int, default=100_000, help="refuse larger grids")
    w.add_argument("--json", action="store_true", help="print the table as JSON")
    w.add_argument("--autoscale", action="store_true",
                   help="rescale each point that overloads (as 'beac scale' does) and run "
                        "it again: the map of the machine, not of the computer's scaling")
    w.set_defaults(func=cmd_sweep)
    c = sub.add_parser("scale", help="choose a patch's scale factors so that no amplifier "
                                     "overloads (Appendix IV, automatically)")
    c.add_argument("patch", help="a patch id or a path to a .toml file")
    c.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a setting to scale for (fuel_energy='46000 ft*lbf'); repeatable")
    _duration_options(c, "to measure the peaks over")
    c.add_argument("--headroom", default="40V", metavar="VOLTS",
                   help="the largest peak any amplifier may reach (default 40V)")
    c.add_argument("--out", metavar="FILE.toml", help="write the rescaled patch here")
    c.add_argument("--json", action="store_true", help="print the scaling as JSON")
    c.set_defaults(func=cmd_scale)
    f = sub.add_parser("fit", help="find the settings whose run gives target metrics "
                                   "(least squares)")
    f.add_argument("patch", help="a patch id")
    f.add_argument("--target", action="append", metavar="NAME=VALUE",
                   help="a metric to reach (frequency_cpm=600, stroke_in=17.5); repeatable")
    f.add_argument("--vary", action="append", metavar="NAME=LO:HI",
                   help="a parameter to vary within LO..HI, in the patch's unit; repeatable")
    f.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a fixed setting; repeatable")
    _duration_options(f, "per run")
    f.add_argument("--max-runs", type=int, default=80, help="most runs the fit may make")
    f.add_argument("--no-autoscale", action="store_true",
                   help="do not rescale runs that overload")
    f.add_argument("--json", action="store_true")
    f.set_defaults(func=cmd_fit)
    s = sub.add_parser("serve", help="start the console server",
                       description="Start the console server.  Everything else it reads "
                       "from BEAC_* environment variables (the job store's directory "
                       "BEAC_STORE_DIR, workers, limits, keys, ...): each is listed with its "
                       "default in server/beac/api/settings.py; it prints where the console "
                       "opens and where its job store is.")
    s.add_argument("--host", help="address to bind (default 127.0.0.1, or BEAC_HOST)")
    s.add_argument("--port", type=int, help="port (default 8000, or BEAC_PORT)")
    s.set_defaults(func=cmd_serve)
    return ap


def _kernel_cached() -> bool:
    """True when numba's cache holds the compiled kernel (it is compiled on first use)."""
    import importlib.util
    spec = importlib.util.find_spec("beac.engine.kernel")
    if spec is None or spec.origin is None:
        return True
    cache = Path(spec.origin).parent / "__pycache__"
    return any(cache.glob("kernel.advance-*.nbi"))


def _warn_if_cold() -> None:
    if not _kernel_cached():
        print("beac: compiling the engine's kernel once (about half a minute)...",
              file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in ("run", "serve", "report", "plot", "sweep", "scale", "fit"):
        _warn_if_cold()
    try:
        return int(args.func(args))
    except BeacError as exc:
        print(f"beac: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:           # `beac run ... | head`: the reader has gone
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
