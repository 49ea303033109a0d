"""Patch files: the text form of a BEAC program, loaded and validated.

A patch is a TOML file in ``patches/`` (see ``docs/patch-format.md``).  It
names its elements as the thesis numbers them (amplifier ``A1``, relay
``R3``, multiplier ``M2``), wires them, gives pot settings (numbers or
expressions of the physical parameters and scale factors, as in Appendix IV),
initial conditions, channels with their scale factors, and the checks and
metrics it declares.

A patch may reuse another by reference (``[include.NAME]``): the included
part's elements, pots, channels and parameters are merged in (under an
optional prefix), its ports (``$x``) are bound to signals of the including
patch, and listed elements may be dropped.  The thesis builds its later
circuits from its earlier ones in the same way.

Loading checks everything it can without compiling: unknown element types and
fields, references to missing elements, pots or relays, malformed inputs,
pot settings outside 0..1, units.  Errors name the file, the element and the
field.
"""

from __future__ import annotations

import contextlib
import difflib
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .elements import TYPES, check_errors, error_fields
from .errors import BeacError, PatchError, a_type, finite_float, shown
from .expressions import RESERVED

ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(\.[A-Za-z][A-Za-z0-9_]*)*$")
POT_RE = re.compile(r"^(?=.{1,80}$)[A-Za-z][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*$")
NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,79}$")
GROUND = "0"
MAX_FILE_BYTES = 1_000_000
MAX_INCLUDE_DEPTH = 8
# Bounds on the work one patch can ask for.  The largest patch of the library
# (pescara_fix2) has 40 elements, 30 wires, at most 4 inputs on an element and 8
# includes; these limits are far above that and keep the worst case to seconds.
MAX_ELEMENTS = 10_000
"""Elements of a patch, its includes' elements counted."""
MAX_INPUTS_PER_ELEMENT = 32
"""Inputs (wires) into one element."""
MAX_INPUTS = 40_000
"""Inputs (wires) of a whole patch."""
MAX_INCLUDES = 64
"""Includes of a patch in all, nested ones counted."""
MAX_INCLUDED_ELEMENTS = 10_000
"""Elements brought in by includes in all (dropped ones counted)."""
MAX_POINTS = 256
"""Breakpoints of one function generator."""
MAX_NESTING = 32
"""Nesting of TOML arrays and tables (tomllib recurses once per level)."""
PATCH_ID_RE = re.compile(r"^[A-Za-z0-9_]{1,80}$")
"""A runnable patch's id, as the API accepts it."""
LIBRARY_ID_RE = re.compile(r"^[A-Za-z0-9_]{1,80}(/[A-Za-z0-9_]{1,80})?$")
"""An id of the library: a patch (``pescara``) or a part (``parts/engine``)."""
INCLUDE_HINT = "includes name a patch of the library (see 'beac patches --parts')"

PATCH_DIR = Path(os.environ.get("BEAC_PATCH_DIR") or
                 Path(__file__).resolve().parents[3] / "patches")
"""The patches of the checkout (``BEAC_PATCH_DIR`` points elsewhere)."""

_TOP_KEYS = {"patch", "parameters", "scale", "derived", "pots", "elements", "channels",
             "include", "ports", "errors", "checks", "metrics", "plot", "watch", "run",
             "teach", "board", "machine"}  # the last three: read by the console only
_PATCH_KEYS = {"title", "figure", "group", "section", "description", "equations", "kind",
               "notes", "keep_parameters"}
_RUN_KEYS = {"until", "rtol", "atol", "max_step", "sample_dt"}
GROUPS = ("basics", "engine", "compressor", "gas spring", "friction", "relays",
          "whole machine", "fixes")


@dataclass
class InputSpec:
    source: str
    gain: Any = 1.0
    pot: str | None = None


@dataclass
class ElementSpec:
    id: str
    type: str
    fields: dict[str, Any]
    origin: str
    part_of: tuple[str, str] | None = None
    """(type, id) of the composite element this one is part of (None: written as is)."""

    def signal_refs(self) -> list[tuple[str, str]]:
        """(field, signal) pairs this element reads (its type's signal fields)."""
        refs: list[tuple[str, str]] = []
        for key in TYPES[self.type].signal_fields():
            if key not in self.fields:
                continue
            if key == "inputs":
                for i, inp in enumerate(self.fields["inputs"]):
                    refs.append((f"inputs[{i}].from", inp.source))
            else:
                refs.append((key, self.fields[key]))
        return refs


@dataclass
class PotSpec:
    name: str
    setting: Any
    meaning: str = ""


@dataclass
class ChannelSpec:
    name: str
    signal: str
    scale: Any = 1.0
    unit: str = "V"
    sign: float = 1.0
    label: str = ""


@dataclass
class ParamSpec:
    name: str
    value: Any
    meaning: str = ""


@dataclass
class Patch:
    """A loaded, validated patch with every include resolved."""

    id: str
    source: str
    title: str
    figure: str
    group: str
    section: str
    description: str
    kind: str
    equations: list[str]
    parameters: dict[str, ParamSpec]
    scale: dict[str, ParamSpec]
    derived: dict[str, ParamSpec]
    pots: dict[str, PotSpec]
    elements: dict[str, ElementSpec]
    channels: dict[str, ChannelSpec]
    ports: dict[str, str]
    errors: dict[str, dict[str, Any]]
    checks: dict[str, dict[str, Any]]
    metrics: dict[str, dict[str, Any]]
    plot: dict[str, Any]
    watch: dict[str, str]
    run: dict[str, Any]
    notes: str = ""
    includes: list[str] = field(default_factory=list)
    keep_parameters: list[str] = field(default_factory=list)
    composites: dict[str, ElementSpec] = field(default_factory=dict)
    """The composite elements as written (``elements`` has what they expand to)."""
    unused_parameters: list[str] = field(default_factory=list)
    """Parameters the patch declares and nothing reads (dropped from ``parameters``): a
    misspelt name in an expression is matched against them too."""

    @property
    def relays(self) -> list[str]:
        return [e.id for e in self.elements.values() if TYPES[e.type].relay]

    @property
    def amplifiers(self) -> list[str]:
        return [e.id for e in self.elements.values() if TYPES[e.type].amplifier]


def _fail(msg: str, source: str, element: str | None = None,
          field: str | None = None) -> PatchError:
    return PatchError(msg, source=source, element=element, field=field)


def _check_keys(table: Mapping[str, Any], allowed: set[str], source: str, where: str,
                element: str | None = None) -> None:
    for key in table:
        if key not in allowed:
            raise _fail(f"unknown key {shown(key)} in {where} (allowed: "
                        f"{', '.join(sorted(allowed))})", source, element, shown(key)[1:-1])


def _expr_value(v: Any, source: str, element: str | None, fld: str) -> Any:
    if isinstance(v, bool) or not isinstance(v, int | float | str):
        raise _fail(f"expected a number or an expression string, got {type(v).__name__}",
                    source, element, fld)
    if not isinstance(v, str):
        finite_float(v, error=PatchError, source=source, element=element, field=fld)
    return v


def library_ids(parts: bool = True) -> list[str]:
    """The ids of the library's patches (and parts), sorted."""
    ids = sorted(p.stem for p in PATCH_DIR.glob("*.toml"))
    if parts:
        ids += sorted(f"parts/{p.stem}" for p in (PATCH_DIR / "parts").glob("*.toml"))
    return ids


def _unknown(ref: str, candidates: list[str], hint: str) -> str:
    close = difflib.get_close_matches(ref, candidates, n=3, cutoff=0.6)
    guess = (": did you mean " + " or ".join(repr(c) for c in close) + "?") if close else ""
    return f"no patch {shown(ref)}{guess} ({hint})"


def library_path(ref: Any, *, field: str = "patch", hint: str = INCLUDE_HINT) -> Path:
    """The file of library id ``ref`` (``pescara``, ``parts/engine``), never a path.

    Includes and the API name patches only by id, so no request can make the
    engine read (and echo) a file outside ``PATCH_DIR``.
    """
    if not isinstance(ref, str) or not LIBRARY_ID_RE.match(ref):
        raise PatchError(f"{shown(ref)} is not a patch id: {hint}", field=field)
    root = PATCH_DIR.resolve()
    cand = (PATCH_DIR / f"{ref}.toml").resolve()
    try:
        cand.relative_to(root)
    except ValueError:
        raise PatchError(f"{shown(ref)} is not in the patch library: {hint}",
                         field=field) from None
    if not cand.is_file():
        raise PatchError(_unknown(ref, library_ids(), hint), field=field)
    return cand


def resolve_path(ref: str, base: Path | None = None) -> Path:
    """A patch id (``fig06_mass_spring``, ``parts/engine``) or a file path.

    A path is for the command line (a user's own patch file); its includes
    still resolve in the library only.  ``base`` is accepted for callers of
    the old signature and not used: nothing is looked up beside a file.
    """
    del base
    if not isinstance(ref, str) or not ref or len(ref) > 300:
        raise PatchError(f"bad patch reference {shown(ref)}", field="patch")
    if LIBRARY_ID_RE.match(ref):
        cand = PATCH_DIR / f"{ref}.toml"
        if cand.exists():
            return cand
    p = Path(ref)
    if p.suffix == ".toml" and p.is_file():
        return p
    raise PatchError(_unknown(ref, library_ids(parts=False), "give a patch id from "
                              "'beac patches' or a path to a .toml file"), field="patch")


def load_runnable(patch_id: str) -> Patch:
    """The runnable patch ``patch_id`` of the library: what a request may name.

    Only an id (``^[A-Za-z0-9_]{1,80}$``) is accepted, never a path; a part
    (``parts/engine``) is refused, and an unknown id gets suggestions.
    """
    hint = "see /api/patches or 'beac patches'"
    if not isinstance(patch_id, str):
        raise PatchError(f"'patch' must be a patch id string, got {type(patch_id).__name__}",
                         field="patch")
    if LIBRARY_ID_RE.match(patch_id) and not PATCH_ID_RE.match(patch_id):
        path = PATCH_DIR / f"{patch_id}.toml"
        if path.is_file():
            raise PatchError(f"'{patch_id}' is a sub-circuit, not a runnable patch ({hint})",
                             field="patch")
    if not PATCH_ID_RE.match(patch_id):
        raise PatchError(f"{shown(patch_id)} is not a patch id (letters, digits and _; {hint})",
                         field="patch")
    path = PATCH_DIR / f"{patch_id}.toml"
    if not path.is_file():
        raise PatchError(_unknown(patch_id, library_ids(parts=False), hint), field="patch")
    patch = load_patch(path)
    if patch.kind != "patch":
        raise PatchError(f"'{patch_id}' is a sub-circuit, not a runnable patch ({hint})",
                         field="patch")
    return patch


def patch_id_for(path: Path) -> str:
    try:
        rel = path.resolve().relative_to(PATCH_DIR)
        return str(rel.with_suffix("")).replace("\\", "/")
    except ValueError:
        return path.stem


def load_patch(ref: str | Path) -> Patch:
    """Load a patch by id or path, resolving includes; validate it."""
    path = ref if isinstance(ref, Path) else resolve_path(ref)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise PatchError(f"cannot read patch file: {exc.strerror}", source=str(path)) from None
    if size > MAX_FILE_BYTES:
        raise PatchError(f"patch file larger than {MAX_FILE_BYTES} bytes", source=path.name)
    text = path.read_text(encoding="utf-8")
    return loads_patch(text, source=path.name, patch_id=patch_id_for(path), base=path.parent)


def loads_patch(text: str, *, source: str = "<patch>", patch_id: str | None = None,
                base: Path | None = None) -> Patch:
    """Load a patch from TOML text (an inline patch, or a file's content)."""
    if not isinstance(text, str):
        raise PatchError(f"patch text must be a string, got {type(text).__name__}",
                         source=source)
    if len(text) > MAX_FILE_BYTES or len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
        raise PatchError(f"patch text larger than {MAX_FILE_BYTES} bytes", source=source)
    budget = _Budget()
    patch = _load(text, source, patch_id or Path(source).stem, base, depth=0, stack=(),
                  budget=budget)
    _check_size(patch, source)
    _prune_pots(patch)
    _validate(patch)
    return patch


class _LimitError(PatchError):
    """A limit on the whole patch was passed (reported at the including patch's include)."""


@dataclass
class _Budget:
    """What one load has used so far of the limits on includes."""

    includes: int = 0
    included_elements: int = 0


def _check_size(patch: Patch, source: str) -> None:
    """The limits on elements and wires, each a PatchError saying the limit and the count."""
    n = len(patch.elements)
    if n > MAX_ELEMENTS:
        raise _fail(f"the patch has {n} elements, more than the {MAX_ELEMENTS} allowed", source,
                    field="elements")
    wires = sum(len(el.fields.get("inputs", ())) for el in patch.elements.values())
    if wires > MAX_INPUTS:
        raise _fail(f"the patch has {wires} inputs (wires), more than the {MAX_INPUTS} allowed",
                    source, field="elements")


def _prune_pots(patch: Patch) -> None:
    """Drop the pots and parameters nothing reads (an include may leave some behind).

    A name the patch derives is no longer a parameter a user could set.
    """
    from .expressions import names_in
    for name in patch.derived:
        patch.parameters.pop(name, None)
        patch.scale.pop(name, None)
    if patch.kind != "patch":
        return
    used: set[str] = set()
    for el in patch.elements.values():
        used.update(i.pot for i in el.fields.get("inputs", []) if i.pot)
        used.update(el.fields[f.name] for f in TYPES[el.type].fields
                    if f.kind == "pot" and f.name in el.fields)
    patch.pots = {k: v for k, v in patch.pots.items() if k in used}
    texts: list[Any] = [p.setting for p in patch.pots.values()]
    texts += [c.scale for c in patch.channels.values()]
    for el in patch.elements.values():
        f = el.fields
        for fdecl in TYPES[el.type].fields:
            val = f.get(fdecl.name)
            if val is None:
                continue
            if fdecl.kind in ("volts", "number"):
                texts.append(val)
            elif fdecl.kind == "limit":
                texts += list(val.values())
            elif fdecl.kind == "inputs":
                texts += [i.gain for i in val]
            elif fdecl.kind == "points":
                texts += [pt[1] for pt in val]
    check = patch.plot.get("check")
    if isinstance(check, dict):
        texts += [v for k, v in check.items() if k in ("exponent", "x0", "y0")]
    names: set[str] = set()
    for t in texts:
        if isinstance(t, str):
            try:
                names |= names_in(t)
            except PatchError:
                continue      # reported when the expression is evaluated
    # names the derived quantities need, transitively
    frontier = set(names)
    while frontier:
        nxt: set[str] = set()
        for n in frontier:
            if n in patch.derived:
                with contextlib.suppress(PatchError):
                    nxt |= names_in(str(patch.derived[n].value)) - names
        names |= nxt
        frontier = nxt
    keep = names | set(patch.keep_parameters)
    patch.unused_parameters = sorted(k for k in patch.parameters if k not in keep)
    patch.parameters = {k: v for k, v in patch.parameters.items() if k in keep}


# what can hide a bracket from the nesting count: strings and comments
_TOML_SKIP = re.compile(
    r'"""(?:[^"\\]|\\.|"(?!""))*"""'    # multi-line basic string
    r"|'''.*?'''"                       # multi-line literal string
    r'|"(?:[^"\\\n]|\\.)*"'             # basic string
    r"|'[^'\n]*'"                       # literal string
    r"|#[^\n]*"                         # comment
    r"|[\[\]{}]", re.DOTALL)


def _toml_nesting(text: str) -> int:
    """How deeply the arrays and inline tables of ``text`` nest (strings, comments skipped)."""
    depth = deepest = 0
    for m in _TOML_SKIP.finditer(text):
        tok = m.group()
        if tok in ("[", "{"):
            depth += 1
            deepest = max(deepest, depth)
        elif tok in ("]", "}"):
            depth = max(depth - 1, 0)
    return deepest


def _doc_nesting(doc: Any) -> int:
    """How deeply the parsed tables and arrays nest (dotted keys nest too), without recursing."""
    deepest = 0
    todo: list[tuple[Any, int]] = [(doc, 1)]
    while todo:
        node, depth = todo.pop()
        if depth > deepest:
            deepest = depth
            if deepest > MAX_NESTING:
                break
        kids = node.values() if isinstance(node, dict) else node
        todo.extend((k, depth + 1) for k in kids if isinstance(k, dict | list))
    return deepest


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    # tomllib recurses once per level of nesting: 2,000 levels would be a RecursionError
    if _toml_nesting(text) > MAX_NESTING:
        raise PatchError(f"arrays and tables nest more than {MAX_NESTING} levels deep",
                         source=source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PatchError(f"not valid TOML: {shown(str(exc), 200)[1:-1]}",
                         source=source) from None
    except (RecursionError, MemoryError):
        raise PatchError(f"arrays and tables nest more than {MAX_NESTING} levels deep",
                         source=source) from None
    if _doc_nesting(doc) > MAX_NESTING:
        raise PatchError(f"tables and keys nest more than {MAX_NESTING} levels deep",
                         source=source)
    return doc


def _load(text: str, source: str, patch_id: str, base: Path | None, depth: int,
          stack: tuple[str, ...], budget: _Budget) -> Patch:
    doc = _parse_toml(text, source)
    _check_keys(doc, _TOP_KEYS, source, "the patch file")
    meta = doc.get("patch", {})
    if not isinstance(meta, dict):
        raise _fail("[patch] must be a table", source, field="patch")
    _check_keys(meta, _PATCH_KEYS, source, "[patch]")
    title = meta.get("title")
    if not isinstance(title, str) or not title.strip():
        raise _fail("every patch needs a title", source, field="patch.title")
    group = str(meta.get("group", "basics"))
    if group not in GROUPS:
        raise _fail(f"group '{group}' is not one of {', '.join(GROUPS)}", source,
                    field="patch.group")
    kind = str(meta.get("kind", "patch"))
    if kind not in ("patch", "part"):
        raise _fail("kind must be 'patch' or 'part'", source, field="patch.kind")
    equations = meta.get("equations", [])
    if not isinstance(equations, list) or not all(isinstance(e, str) for e in equations):
        raise _fail("equations must be a list of strings", source, field="patch.equations")

    patch = Patch(
        id=patch_id, source=source, title=title.strip(), figure=str(meta.get("figure", "")),
        group=group, section=str(meta.get("section", "")),
        description=str(meta.get("description", "")).strip(), kind=kind, equations=equations,
        parameters={}, scale={}, derived={}, pots={}, elements={}, channels={}, ports={},
        errors={}, checks={}, metrics={}, plot={}, watch={}, run={},
        notes=str(meta.get("notes", "")).strip(),
        keep_parameters=[str(k) for k in meta.get("keep_parameters", [])])

    # includes first, so the including patch overrides what it names again
    inc = doc.get("include", {})
    if not isinstance(inc, dict):
        raise _fail("[include] must be a table of tables", source, field="include")
    for name, spec in inc.items():
        budget.includes += 1
        if budget.includes > MAX_INCLUDES:
            raise _LimitError(f"more than {MAX_INCLUDES} includes in all (nested ones "
                              "counted)", source=source, field=f"include.{name}")
        try:
            _merge_include(patch, name, spec, source, base, depth, stack + (patch_id,), budget)
        except _LimitError as exc:
            if depth:
                raise
            # a limit is the whole patch's: name the include of the patch that passed it
            raise _LimitError(exc.message, source=source, field=f"include.{name}") from None

    for section, target in (("parameters", patch.parameters), ("scale", patch.scale),
                            ("derived", patch.derived)):
        tbl = doc.get(section, {})
        if not isinstance(tbl, dict):
            raise _fail(f"[{section}] must be a table", source, field=section)
        for name, val in tbl.items():
            if not NAME_RE.match(name):
                raise _fail(f"{shown(name)} is not a valid name (letters, digits, _)", source,
                            field=f"{section}.{name}")
            if name in RESERVED:
                raise _fail(f"{shown(name)} is the name of a "
                            f"{'constant' if name in ('pi', 'e') else 'function'} in "
                            "expressions: give it another name", source,
                            field=f"{section}.{name}")
            meaning = ""
            if isinstance(val, dict):
                _check_keys(val, {"value", "meaning"}, source, f"[{section}.{name}]")
                meaning = str(val.get("meaning", ""))
                if "value" not in val:
                    raise _fail("missing 'value'", source, field=f"{section}.{name}")
                val = val["value"]
            target[name] = ParamSpec(name, _expr_value(val, source, None, f"{section}.{name}"),
                                     meaning)
            if section != "derived":
                from .units import parse_quantity
                parse_quantity(val, source=source, field=name)   # units checked now

    pots = doc.get("pots", {})
    if not isinstance(pots, dict):
        raise _fail("[pots] must be a table", source, field="pots")
    for name, val in pots.items():
        if not POT_RE.match(name):
            raise _fail(f"{shown(name)} is not a valid pot name", source, field=f"pots.{name}")
        meaning = ""
        if isinstance(val, dict):
            _check_keys(val, {"setting", "meaning"}, source, f"[pots.\"{name}\"]")
            if "setting" not in val:
                raise _fail("missing 'setting'", source, field=f"pots.{name}.setting")
            meaning = str(val.get("meaning", ""))
            val = val["setting"]
        patch.pots[name] = PotSpec(name, _expr_value(val, source, None, f"pots.{name}"), meaning)

    ports = doc.get("ports", {})
    if not isinstance(ports, dict) or not all(isinstance(v, str) for v in ports.values()):
        raise _fail("[ports] must map port names to descriptions", source, field="ports")
    for name in ports:
        if not NAME_RE.match(name):
            raise _fail(f"{shown(name)} is not a valid port name", source, field=f"ports.{name}")
    patch.ports.update(ports)

    elements = doc.get("elements", {})
    if not isinstance(elements, dict):
        raise _fail("[elements] must be a table of tables", source, field="elements")
    if len(elements) + len(patch.elements) > MAX_ELEMENTS:
        raise _fail(f"the patch has {len(elements) + len(patch.elements)} elements, more than "
                    f"the {MAX_ELEMENTS} allowed", source, field="elements")
    for eid, spec in elements.items():
        if eid in patch.elements:
            raise _fail(f"element {shown(eid)} is defined twice (an include already has it; add it "
                        "to that include's 'drop' list to replace it)", source, eid)
        el = _element(eid, spec, source)
        if TYPES[el.type].expand is not None:
            patch.composites[eid] = el
        for part in _expanded(el, source):
            if part.id in patch.elements:
                raise _fail(f"element {shown(part.id)}, part of the {el.type} {shown(eid)}, "
                            "is defined twice", source, part.id)
            patch.elements[part.id] = part

    chans = doc.get("channels", {})
    if not isinstance(chans, dict):
        raise _fail("[channels] must be a table", source, field="channels")
    for name, spec in chans.items():
        patch.channels[name] = _channel(name, spec, source)

    errs = doc.get("errors", {})
    if not isinstance(errs, dict):
        raise _fail("[errors] must be a table of element tables", source, field="errors")
    for eid, spec in errs.items():
        if not isinstance(spec, dict):
            raise _fail("must be a table of error fields", source, eid, f"errors.{eid}")
        patch.errors.setdefault(eid, {}).update(spec)

    for section in ("checks", "metrics"):
        tbl = doc.get(section, {})
        if not isinstance(tbl, dict) or not all(isinstance(v, dict) for v in tbl.values()):
            raise _fail(f"[{section}] must be a table of tables", source, field=section)
        getattr(patch, section).update(tbl)
    plot = doc.get("plot", {})
    if not isinstance(plot, dict):
        raise _fail("[plot] must be a table", source, field="plot")
    patch.plot.update(plot)
    watch = doc.get("watch", {})
    if not isinstance(watch, dict) or not all(isinstance(v, str) for v in watch.values()):
        raise _fail("[watch] must map names to signals", source, field="watch")
    patch.watch.update(watch)
    run = doc.get("run", {})
    if not isinstance(run, dict):
        raise _fail("[run] must be a table", source, field="run")
    _check_keys(run, _RUN_KEYS, source, "[run]")
    for k, v in run.items():
        x = finite_float(v, error=PatchError, what="a positive number", source=source,
                         field=f"run.{k}")
        if x <= 0:
            raise _fail("must be a positive number", source, field=f"run.{k}")
    patch.run.update(run)
    return patch


def _element(eid: str, spec: Any, source: str) -> ElementSpec:
    if not ID_RE.match(eid) or len(eid) > 40:
        raise _fail(f"{shown(eid)} is not a valid element id (e.g. A1, R3, M2)", source, eid)
    if not isinstance(spec, dict):
        raise _fail("an element must be a table", source, eid)
    etype = spec.get("type")
    if etype not in TYPES:
        raise _fail(f"unknown element type {shown(etype)} (known: {', '.join(sorted(TYPES))})",
                    source, eid, "type")
    t = TYPES[etype]
    allowed = {"type", *t.required, *t.optional}
    _check_keys(spec, allowed, source, f"element {eid} ({etype})", eid)
    for req in t.required:
        if req not in spec:
            raise _fail(f"{a_type(etype)} needs '{req}'", source, eid, req)
    fields: dict[str, Any] = {}
    for key, val in spec.items():
        if key == "type":
            continue
        fdecl = t.field(key)
        assert fdecl is not None        # guarded by _check_keys
        kind = fdecl.kind
        if kind == "inputs":
            if not isinstance(val, list) or not val:
                raise _fail("'inputs' must be a non-empty list of {from=..., gain=..., pot=...}",
                            source, eid, "inputs")
            if len(val) > MAX_INPUTS_PER_ELEMENT:
                raise _fail(f"{len(val)} inputs, more than the {MAX_INPUTS_PER_ELEMENT} an "
                            "element may have", source, eid, "inputs")
            fields[key] = [_input(v, source, eid, i) for i, v in enumerate(val)]
        elif kind in ("signal", "element", "pot"):
            if not isinstance(val, str) or not val:
                raise _fail("must be a signal or element name string", source, eid, key)
            fields[key] = val
        elif kind in ("volts", "number"):
            fields[key] = _expr_value(val, source, eid, key)
        elif kind == "limit":
            if not isinstance(val, dict):
                raise _fail(f"{key} must be {{lo = ..., hi = ...}}", source, eid, key)
            _check_keys(val, {"lo", "hi"}, source, f"element {eid} {key}", eid)
            if not val:
                raise _fail(f"{key} needs lo, hi or both", source, eid, key)
            fields[key] = {k: _expr_value(v, source, eid, f"{key}.{k}") for k, v in val.items()}
        elif kind == "reset":
            if not isinstance(val, dict) or "relay" not in val:
                raise _fail(f"{key} must be {{relay = \"R1\", when = \"energized\"|\"released\"}}",
                            source, eid, key)
            _check_keys(val, {"relay", "when"}, source, f"element {eid} {key}", eid)
            when = val.get("when", "energized")
            if when not in ("energized", "released"):
                raise _fail(f"{key}.when must be 'energized' or 'released'", source, eid,
                            f"{key}.when")
            fields[key] = {"relay": str(val["relay"]), "when": when}
        elif kind == "choice":
            if val not in fdecl.choices:
                raise _fail(f"{key} must be one of {', '.join(fdecl.choices)}", source, eid, key)
            fields[key] = val
        elif kind == "points":
            fields[key] = _points(val, source, eid)
        elif kind == "text":
            fields[key] = str(val)
        else:  # pragma: no cover - guarded by elements.register
            raise _fail(f"unhandled field {shown(key)}", source, eid, key)
    return ElementSpec(eid, etype, fields, source)


def _expanded(el: ElementSpec, source: str, depth: int = 0) -> list[ElementSpec]:
    """``el``, or the elements a composite type makes it of (``ElementType.expand``).

    The composite's own fields were checked by :func:`_element`; the elements it
    expands to are read like any other, so their fields are checked too.  Their
    ids are the composite's (its output) and ``ID.NAME`` (its insides).
    """
    t = TYPES[el.type]
    if t.expand is None:
        return [el]
    if depth >= MAX_INCLUDE_DEPTH:
        raise _fail(f"composite elements nest more than {MAX_INCLUDE_DEPTH} deep", source, el.id)
    try:
        tables = t.expand(el.id, el.fields)
    except PatchError as exc:
        # expand() is given the element, not the file: its errors name the file as all do
        # (the error itself is kept: its kind, and what an ExpressionError knows)
        if not exc.source:
            exc.source, exc.element = source, exc.element or el.id
            exc.args = (str(exc),)
        raise
    if not isinstance(tables, dict) or el.id not in tables:
        raise _fail(f"the {el.type} element type expands {el.id} to no element named "
                    f"{shown(el.id)} (its output): fix its expand()", source, el.id)
    out: list[ElementSpec] = []
    for sid, tbl in tables.items():
        if sid != el.id and not (isinstance(sid, str) and sid.startswith(el.id + ".")):
            raise _fail(f"the {el.type} element type expands {el.id} to {shown(sid)}: the "
                        f"elements it makes are named {el.id} and {el.id}.NAME", source, el.id)
        try:
            sub = _element(sid, tbl, source)
        except PatchError as exc:
            if sid == el.id or exc.element != sid:
                raise
            raise _fail(f"{exc.message} (in {shown(sid)}, part of the {el.type} {el.id})",
                        source, el.id, exc.field) from None
        if sub.part_of is None:
            sub.part_of = (el.type, el.id)
        out += _expanded(sub, source, depth + 1)
    for sub in out:
        sub.part_of = el.part_of or sub.part_of
    return out


def _input(v: Any, source: str, eid: str, i: int) -> InputSpec:
    fld = f"inputs[{i}]"
    if isinstance(v, str):
        return InputSpec(v)
    if not isinstance(v, dict):
        raise _fail("an input must be a signal name or {from=..., gain=..., pot=...}",
                    source, eid, fld)
    _check_keys(v, {"from", "gain", "pot"}, source, f"element {eid} {fld}", eid)
    if "from" not in v or not isinstance(v["from"], str):
        raise _fail("an input needs 'from' (the signal it reads)", source, eid, f"{fld}.from")
    pot = v.get("pot")
    if pot is not None and not isinstance(pot, str):
        raise _fail("pot must be a pot name", source, eid, f"{fld}.pot")
    gain = _expr_value(v.get("gain", 1.0), source, eid, f"{fld}.gain")
    return InputSpec(v["from"], gain, pot)


def _points(val: Any, source: str, eid: str) -> list[tuple[float, Any]]:
    """Breakpoints [x, y]: x in volts (numbers), y a number or an expression (volts)."""
    if not isinstance(val, list) or len(val) < 2:
        raise _fail("points must be a list of at least two [x, y] pairs (volts)", source, eid,
                    "points")
    if len(val) > MAX_POINTS:
        raise _fail(f"{len(val)} breakpoints, more than the {MAX_POINTS} a function generator "
                    "may have", source, eid, "points")
    pts: list[tuple[float, Any]] = []
    for i, p in enumerate(val):
        if (not isinstance(p, list) or len(p) != 2 or isinstance(p[0], bool)
                or not isinstance(p[0], int | float)):
            raise _fail("each point must be [x, y] with x a finite number of volts", source, eid,
                        f"points[{i}]")
        x = finite_float(p[0], error=PatchError, what="a finite number of volts", source=source,
                         element=eid, field=f"points[{i}]")
        pts.append((x, _expr_value(p[1], source, eid, f"points[{i}]")))
    xs = [p[0] for p in pts]
    if any(b <= a for a, b in zip(xs, xs[1:], strict=False)):
        raise _fail("breakpoints must have strictly increasing x", source, eid, "points")
    return pts


def _channel(name: str, spec: Any, source: str) -> ChannelSpec:
    if not NAME_RE.match(name):
        raise _fail(f"{shown(name)} is not a valid channel name", source, field=f"channels.{name}")
    if isinstance(spec, str):
        return ChannelSpec(name, spec)
    if not isinstance(spec, dict):
        raise _fail("a channel must be a signal name or a table", source,
                    field=f"channels.{name}")
    _check_keys(spec, {"signal", "scale", "unit", "sign", "label"}, source,
                f"[channels.{name}]")
    if "signal" not in spec or not isinstance(spec["signal"], str):
        raise _fail("a channel needs 'signal'", source, field=f"channels.{name}.signal")
    sign = spec.get("sign", 1)
    if sign not in (1, -1):
        raise _fail("sign must be 1 or -1", source, field=f"channels.{name}.sign")
    unit = spec.get("unit", "V")
    if not isinstance(unit, str):
        raise _fail("unit must be a string", source, field=f"channels.{name}.unit")
    from .units import parse_unit
    parse_unit(unit, source=source, field=f"channels.{name}.unit")     # checked now
    return ChannelSpec(name, spec["signal"],
                       _expr_value(spec.get("scale", 1.0), source, None, f"channels.{name}.scale"),
                       unit, float(sign), str(spec.get("label", name)))


def _merge_include(patch: Patch, name: str, spec: Any, source: str, base: Path | None,
                   depth: int, stack: tuple[str, ...], budget: _Budget) -> None:
    fld = f"include.{name}"
    if not isinstance(spec, dict):
        raise _fail("an include must be a table {patch=..., prefix=..., ports={...}}", source,
                    field=fld)
    _check_keys(spec, {"patch", "prefix", "ports", "drop"}, source, f"[{fld}]")
    if depth >= MAX_INCLUDE_DEPTH:
        raise _fail("includes nested too deeply", source, field=fld)
    ref = spec.get("patch")
    if not isinstance(ref, str):
        raise _fail("needs 'patch' (a patch id such as parts/engine)", source, field=f"{fld}.patch")
    try:
        path = library_path(ref)
    except PatchError as exc:
        raise _fail(exc.message, source, field=f"{fld}.patch") from None
    pid = ref
    if pid in stack:
        raise _fail(f"include cycle: {' -> '.join(stack + (pid,))}", source, field=f"{fld}.patch")
    sub = _load(path.read_text(encoding="utf-8"), path.name, pid, path.parent, depth + 1, stack,
                budget)
    budget.included_elements += len(sub.elements)
    if budget.included_elements > MAX_INCLUDED_ELEMENTS:
        raise _LimitError(f"includes bring in {budget.included_elements} elements in all "
                          f"(nested ones counted at each level), more than the "
                          f"{MAX_INCLUDED_ELEMENTS} allowed", source=source, field=fld)
    prefix = spec.get("prefix", "")
    if not isinstance(prefix, str) or (prefix and not NAME_RE.match(prefix)):
        raise _fail("prefix must be a name (or empty to merge)", source, field=f"{fld}.prefix")
    binds = spec.get("ports", {})
    if not isinstance(binds, dict) or not all(isinstance(v, str) for v in binds.values()):
        raise _fail("ports must map the part's ports to signals", source, field=f"{fld}.ports")
    for port in binds:
        if port not in sub.ports:
            raise _fail(f"'{sub.id}' has no port {shown(port)} (its ports: "
                        f"{', '.join(sub.ports) or 'none'})", source, field=f"{fld}.ports.{port}")
    drop = spec.get("drop", [])
    if not isinstance(drop, list) or not all(isinstance(d, str) for d in drop):
        raise _fail("drop must be a list of element ids", source, field=f"{fld}.drop")
    for d in drop:
        if d not in sub.elements:
            raise _fail(f"'{sub.id}' has no element {shown(d)} to drop", source,
                        field=f"{fld}.drop")

    def ren(eid: str) -> str:
        return f"{prefix}.{eid}" if prefix else eid

    def sig(s: str) -> str:
        if s.startswith("$"):
            port = s[1:]
            if port in binds:
                return binds[port]
            if port in sub.ports:
                # leave unbound ports as ports of the including patch
                patch.ports.setdefault(port, sub.ports[port])
                return s
            return s
        if s == GROUND:
            return s
        return ren(s)

    for pname, p in {**sub.parameters}.items():
        patch.parameters.setdefault(pname, p)
    for pname, p in sub.scale.items():
        patch.scale.setdefault(pname, p)
    for pname, p in sub.derived.items():
        patch.derived.setdefault(pname, p)
    for pname, pot in sub.pots.items():
        patch.pots[ren(pname)] = PotSpec(ren(pname), pot.setting, pot.meaning)
    def renamed(el: ElementSpec, new_id: str) -> ElementSpec:
        f = dict(el.fields)
        for fdecl in TYPES[el.type].fields:
            key = fdecl.name
            if key not in f:
                continue
            if fdecl.kind == "inputs":
                f[key] = [InputSpec(sig(i.source), i.gain, ren(i.pot) if i.pot else None)
                          for i in f[key]]
            elif fdecl.kind == "signal":
                f[key] = sig(f[key])
            elif fdecl.kind in ("element", "pot"):
                f[key] = ren(f[key])
            elif fdecl.kind == "reset":
                f[key] = {**f[key], "relay": ren(f[key]["relay"])}
        part_of = (el.part_of[0], ren(el.part_of[1])) if el.part_of else None
        return ElementSpec(new_id, el.type, f, el.origin, part_of)

    for eid, el in sub.elements.items():
        if eid in drop:
            continue
        new_id = ren(eid)
        if new_id in patch.elements:
            raise _fail(f"element {shown(new_id)} from include {shown(name)} collides with "
                        "another; use a prefix", source, new_id, f"{fld}")
        patch.elements[new_id] = renamed(el, new_id)
    for eid, el in sub.composites.items():
        if eid not in drop:
            patch.composites[ren(eid)] = renamed(el, ren(eid))
    for cname, ch in sub.channels.items():
        if ch.signal.split(".")[0] in drop:
            continue
        new = f"{prefix}_{cname}" if prefix else cname
        patch.channels.setdefault(new, ChannelSpec(new, sig(ch.signal), ch.scale, ch.unit,
                                                   ch.sign, ch.label))
    for eid, errs in sub.errors.items():
        patch.errors.setdefault(ren(eid), {}).update(errs)
    for wname, s in sub.watch.items():
        patch.watch.setdefault(f"{prefix}_{wname}" if prefix else wname, sig(s))
    for k, v in sub.run.items():
        patch.run.setdefault(k, v)
    patch.includes.append(sub.id)
    patch.includes.extend(sub.includes)


def _validate(patch: Patch) -> None:
    """Cross-references: every signal, pot, relay and driver must exist."""
    src = patch.source
    for el in patch.composites.values():     # first: the fields their user wrote
        _validate_element(patch, el)
    for el in patch.elements.values():
        try:
            _validate_element(patch, el)
        except PatchError as exc:
            if el.part_of is None:
                raise
            # a composite's user wrote the composite, not the elements it is made of
            ctype, cid = el.part_of
            raise _fail(f"{exc.message} (in {shown(el.id)}, part of the {ctype} {cid})", src,
                        cid, exc.field) from None
    _validate_tables(patch)


def _validate_element(patch: Patch, el: ElementSpec) -> None:
    """One element's cross-references (its type's signal, element and pot fields)."""
    src = patch.source
    els = patch.elements
    for fld, ref in el.signal_refs():
        if ref == GROUND:
            continue
        if ref.startswith("$"):
            if patch.kind == "patch":
                raise _fail(f"port {shown(ref)} is not bound: a runnable patch must wire it",
                            src, el.id, fld)
            if ref[1:] not in patch.ports:
                raise _fail(f"unknown port {shown(ref)} (declare it under [ports])", src,
                            el.id, fld)
            continue
        if ref not in els:
            raise _fail(f"unknown signal {shown(ref)}: no element has that id", src, el.id, fld)
        if TYPES[els[ref].type].relay:
            raise _fail(f"{shown(ref)} is a relay; wire its contacts through a switch", src,
                        el.id, fld)
    for i, inp in enumerate(el.fields.get("inputs", [])):
        if inp.pot is not None and inp.pot not in patch.pots:
            raise _fail(f"unknown pot '{inp.pot}' (declare it under [pots])", src, el.id,
                        f"inputs[{i}].pot")
    for fdecl in TYPES[el.type].fields:
        key = fdecl.name
        if key not in el.fields:
            continue
        val = el.fields[key]
        if fdecl.kind == "pot" and val not in patch.pots:
            raise _fail(f"unknown pot '{val}'", src, el.id, key)
        elif fdecl.kind == "element" and (val not in els or els[val].type not in fdecl.of):
            msg = (fdecl.hint.format(ref=shown(val)) if fdecl.hint
                   else f"'{val}' is not a {' or '.join(fdecl.of)} of this patch")
            raise _fail(msg, src, el.id, key)
        elif fdecl.kind == "reset":
            r = val["relay"]
            if r not in els or not TYPES[els[r].type].relay:
                raise _fail(f"'{r}' is not a relay of this patch", src, el.id,
                            f"{key}.relay")


def _validate_tables(patch: Patch) -> None:
    """The channels, watches and hardware errors name elements of the patch."""
    src = patch.source
    els = patch.elements
    for name, ch in patch.channels.items():
        if ch.signal not in els:
            raise _fail(f"channel reads unknown signal '{ch.signal}'", src,
                        field=f"channels.{name}.signal")
    for name, s in patch.watch.items():
        if s not in els:
            raise _fail(f"watch reads unknown signal '{s}'", src, field=f"watch.{name}")
    for eid, errs in patch.errors.items():
        if eid not in els:
            raise _fail(f"hardware errors given for unknown element {shown(eid)}", src,
                        field=f"errors.{eid}")
        check_element_errors(patch, eid, errs, error=PatchError, field_prefix=f"errors.{eid}",
                             source=src)
    if patch.kind == "patch" and not patch.elements:
        raise _fail("a patch needs at least one element", src, field="elements")


def check_element_errors(patch: Patch, eid: str, errs: Mapping[str, Any], *,
                         error: type[BeacError], field_prefix: str,
                         source: str | None = None) -> None:
    """:func:`elements.check_errors` for element ``eid`` of ``patch`` (a patch's
    ``[errors]`` or a run's settings).  For an element a composite was made of, the error
    says which of the composite's parts has which hardware errors (they are set on the
    parts)."""
    el = patch.elements[eid]
    try:
        check_errors(el.type, errs, error=error, element=eid, field_prefix=field_prefix,
                     source=source)
    except BeacError as exc:
        if el.part_of is None:
            raise
        ctype, cid = el.part_of
        parts = [f"{p.id} ({p.type}: {', '.join(error_fields(p.type)) or 'none'})"
                 for p in patch.elements.values() if p.part_of == el.part_of]
        raise error(f"{exc.message}; {shown(eid)} is part of the {ctype} {cid}, whose parts "
                    f"have their own hardware errors: {', '.join(parts)}", source=source,
                    element=eid, field=exc.field) from None


def list_patches(include_parts: bool = False) -> list[Patch]:
    """Every patch in ``patches/``, sorted by figure order."""
    out = []
    for path in sorted(PATCH_DIR.rglob("*.toml")):
        p = load_patch(path)
        if p.kind == "part" and not include_parts:
            continue
        out.append(p)
    return out

