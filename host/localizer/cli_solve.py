"""``python -m host.localizer solve``: camera pose from JSON lines.

Each input line is one JSON object; each output line one JSON object.  A bad line gives
``{"ok": false, "error": ...}`` and the stream goes on.  Input is read in chunks (what is
available, up to 64 KiB): the complete lines of a chunk are solved together through the
native batch solver and their results written and flushed before the next read, so a
live producer gets its answers at once and a file streams at batch speed.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Optional

import numpy as np
import orjson

from mrobot_common import cliargs

from . import gn_native
from . import intrinsics as _intr
from . import solve_native as sn
from .solver import (DEFAULT_PRIOR_SIGMA_DEG, DEFAULT_PRIOR_SIGMA_MM, SELECTED_BY_NAME,
                     solve)

DESCRIPTION = """\
Read one JSON object per line (stdin or FILE), write one JSON object per line.

Input keys:
  fc [fx, fy], cc [cx, cy]   focal length and principal point (px); required unless
                             --intrinsics is given (line values override the file)
  kc [5 numbers]             optional Bouguet distortion (= OpenCV k1,k2,p1,p2,k3)
  alpha_c                    optional skew
  world [[x,y,z], ...]       landmark world coordinates (mm), 3 or more
  pixels [[u,v], ...]        their distorted pixel coordinates, same order
  prior {position, rotation, sigma_mm, sigma_deg}
                             optional last pose (world mm; 3x3 world->camera)
  id                         optional, copied to the output
Every number must be a JSON number (true/false are rejected).

Output keys: ok, position [x,y,z] mm (optical centre, world frame), axis (unit
optical axis, world frame), rotation (3x3 world->camera), candidates (every real
P3P root: position, rotation, axis, distances, reprojection_px), chosen (index into
candidates), selected_by (unique | landmarks | prior | ambiguous | none),
covariance (6x6 over x,y,z mm and world-frame rotation rx,ry,rz rad, for
--sigma-px pixel noise), reprojection_px (RMS), error, n_landmarks, triple,
runner_up_px, global_start, id, line (input line number).  The output is compact
JSON (no spaces), numbers in their shortest round-trip form."""

EPILOG = """\
examples:
  # the thesis camera 2 m from the board (Table 3.1), landmarks 1, 4, 7, 10 of circle 1
  echo '{"fc":[1627.6,1629.9],"cc":[333.9088,246.3799],"kc":[-0.335,-0.2882,0.0007,-0.0012,0],"world":[[244,0,0],[0,244,0],[-244,0,0],[0,-244,0]],"pixels":[[150.36,257.0],[346.8,367.82],[515.74,234.09],[314.38,102.74]]}' | python -m host.localizer solve
  # -> "ok":true,"position":[-132.8,-1493.7,1549.4], ... (Table 3.1 row 1,5,9)
  # three landmarks are usually ambiguous: give the last pose as a prior
  ... "prior":{"position":[-100,-1500,1500]} ...
  python -m host.localizer solve --intrinsics cam.json observations.jsonl
  python -m host.localizer tables --help     # the Ch. 3.2 error-analysis reproduction

exit codes: 0 input processed (bad lines are reported in the output and counted on
stderr), 1 the input file cannot be read (I/O error), 2 usage error, unreadable
--intrinsics, or input that is not UTF-8 text (the lines before it are answered)."""

_INTR_KEYS = ("fc", "cc", "kc", "alpha_c")
CHUNK = 1 << 16


class LineError(ValueError):
    pass


NO_ID = object()


def _json_literal(v) -> str:
    """The value as it was written in JSON (shortened)."""
    try:
        text = orjson.dumps(v).decode()
    except TypeError:
        text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _is_number(v) -> bool:
    t = type(v)
    return t is float or t is int


def _numbers(key: str, value, n: Optional[int] = None) -> list:
    """A flat list of n JSON numbers (booleans rejected)."""
    if type(value) is not list or (n is not None and len(value) != n):
        raise LineError(f"field '{key}': expected {n if n else 'a list of'} numbers, "
                        f"got {_json_literal(value)}")
    for v in value:
        if not _is_number(v):
            raise LineError(f"field '{key}': expected numbers, got {_json_literal(v)}")
    return value


def _points(obj: dict, key: str, dim: int, exact: bool) -> np.ndarray:
    """[k, dim] floats of a list of dim-number lists.  exact: check every element's JSON
    type (a line with a true/false token somewhere); else numpy's dtype tells numbers
    (kind f or i) from anything else, and only then the elements are looked at."""
    if key not in obj:
        raise LineError(f"field '{key}': missing")
    rows = obj[key]
    if type(rows) is not list or not rows:
        raise LineError(f"field '{key}': expected a list of {dim}-number lists")
    if not exact:
        try:
            a = np.array(rows)
        except (ValueError, TypeError, OverflowError):
            a = None
        if a is not None and a.dtype.kind in "fi" and a.ndim == 2 and a.shape[1] == dim:
            return a.astype(float, copy=False)
    for r in rows:
        if type(r) is not list or len(r) != dim:
            raise LineError(f"field '{key}': expected a list of {dim}-number lists, "
                            f"got {_json_literal(r)}")
        for v in r:
            if not _is_number(v):
                raise LineError(f"field '{key}': expected numbers, got {_json_literal(v)}")
    try:
        return np.array(rows, dtype=float)
    except OverflowError:
        raise LineError(f"field '{key}': number out of range") from None


def _intrinsics_for(obj: dict, base: Optional[_intr.Intrinsics], cache: dict, exact: bool):
    """(Intrinsics, camera row) of a line, cached by the values given.  Without a
    true/false token on the line (exact False) no value can be a boolean, so a key seen
    before (equal values of the same types) is known good."""
    if not exact:
        g = obj.get
        fc, cc, kc, al = g("fc"), g("cc"), g("kc"), g("alpha_c")
        try:
            hit = cache.get((None if fc is None else tuple(fc), None if cc is None else tuple(cc),
                             None if kc is None else tuple(kc), al))
        except TypeError:                         # not a list, or unhashable
            hit = None
        if hit is not None:
            return hit
    given = []
    for key in _INTR_KEYS:
        v = obj.get(key)
        if v is None:
            given.append(None)
        elif key == "alpha_c":
            if not _is_number(v):
                raise LineError(f"field 'alpha_c': expected a number, got {_json_literal(v)}")
            given.append(v)
        else:
            given.append(tuple(_numbers(key, v)))
    ck = tuple(given)
    hit = cache.get(ck)
    if hit is not None:
        return hit
    d: dict[str, Any] = _intr.to_dict(base) if base is not None else {}
    for key, v in zip(_INTR_KEYS, given):
        if v is not None:
            d[key] = list(v) if isinstance(v, tuple) else v
    if "fc" not in d or "cc" not in d:
        missing = "fc" if "fc" not in d else "cc"
        raise LineError(f"field '{missing}': missing (give it on the line or use --intrinsics)")
    try:
        intr = _intr.from_dict(d)
    except _intr.IntrinsicsError as e:
        raise LineError(str(e)) from None
    if len(cache) > 256:
        cache.clear()
    cache[ck] = hit = (intr, sn.cam_row(intr))
    return hit


def _prior(obj: dict) -> Optional[dict]:
    pr = obj.get("prior")
    if pr is None:
        return None
    if not isinstance(pr, dict):
        raise LineError("field 'prior': expected an object {position, rotation}")
    out = {}
    pos = pr.get("position")
    if pos is not None:
        out["position"] = np.asarray(_numbers("prior.position", pos, 3), dtype=float)
    rot = pr.get("rotation")
    if rot is not None:
        flat = rot
        if type(rot) is list and len(rot) == 3 and all(type(r) is list for r in rot):
            flat = [v for r in rot for v in r]
        out["rotation"] = np.asarray(_numbers("prior.rotation", flat, 9),
                                     dtype=float).reshape(3, 3)
    for key in ("position", "rotation"):
        if key in out and not np.all(np.isfinite(out[key])):
            raise LineError(f"field 'prior.{key}': values must be finite")
    for key in ("sigma_mm", "sigma_deg"):
        v = pr.get(key)
        if v is not None:
            if not _is_number(v):
                raise LineError(f"field 'prior.{key}': expected a number, got {_json_literal(v)}")
            v = float(v)
            if not (v > 0 and np.isfinite(v)):
                raise LineError(f"field 'prior.{key}': must be a positive number")
            out[key] = v
    if "position" not in out and "rotation" not in out:
        raise LineError("field 'prior': needs position and/or rotation")
    return out


class NotUTF8(ValueError):
    def __init__(self, byte: int, column: int):
        super().__init__(f"not UTF-8 text (byte 0x{byte:02x} at column {column})")


def _parse(line: bytes | str, base, cache, deferred=False):
    """-> (obj or None, (intr, cam, world, pixels, prior) or an error dict).  world and
    pixels are checked arrays, or with ``deferred`` (and no true/false token on the
    line) the raw lists, converted for a whole batch at once by the caller.  Raises
    NotUTF8."""
    try:
        obj = orjson.loads(line)
    except orjson.JSONDecodeError as e:
        if isinstance(line, bytes):
            try:
                line.decode("utf-8")
            except UnicodeDecodeError as u:
                raise NotUTF8(line[u.start], u.start + 1) from None
        return None, {"ok": False, "error": f"invalid JSON: {e}"}
    if not isinstance(obj, dict):
        return None, {"ok": False, "error": "expected a JSON object"}
    raw = line if isinstance(line, bytes) else line.encode("utf-8", "replace")
    exact = b"true" in raw or b"false" in raw
    try:
        intr, cam = _intrinsics_for(obj, base, cache, exact)
        if deferred and not exact:
            w, p = obj.get("world"), obj.get("pixels")
            if type(w) is not list or type(p) is not list or not w:
                deferred = False              # let _points name the problem
        if not deferred or exact:
            w = _points(obj, "world", 3, True)
            p = _points(obj, "pixels", 2, True)
        prior = _prior(obj)
    except LineError as e:
        return obj, {"ok": False, "error": str(e)}
    return obj, (intr, cam, w, p, prior)


def solve_line(line: str, base: Optional[_intr.Intrinsics] = None, sigma_px: float = 1.0,
               refine: bool = True) -> dict:
    """One input line -> one output dict (never raises); the per-line reference of the
    batched stream."""
    try:
        obj, res = _parse(line, base, {})
    except NotUTF8 as e:
        obj, res = None, {"ok": False, "error": str(e)}
    if isinstance(res, dict):
        out = res
    else:
        intr, _, w, p, prior = res
        out = solve(intr, w, p, prior=prior, sigma_px=sigma_px, refine=refine).to_dict()
    if obj is not None and "id" in obj:
        out["id"] = obj["id"]
    return out


# ------------------------------------------------------------ batched output
_OPT = orjson.OPT_SERIALIZE_NUMPY
_NULL = b"null"


def _row_texts(a: np.ndarray, fin=None) -> list:
    """JSON text of every a[i] (a: [n, ...] floats), from one orjson call over the block;
    b"null" where ``fin`` (a mask [n]) is False."""
    b = orjson.dumps(np.ascontiguousarray(a), option=_OPT)
    d = a.ndim - 1
    opn, cls = b"[" * d, b"]" * d
    parts = b[1 + d:len(b) - 1 - d].split(cls + b"," + opn)
    if d:
        parts = [opn + x + cls for x in parts]
    if fin is not None and not fin.all():
        for i in np.nonzero(~fin)[0].tolist():
            parts[i] = _NULL
    return parts


_CAND = b'{"position":%s,"rotation":%s,"axis":%s,"distances":%s,"reprojection_px":%s}'
_HEAD = (b'{"ok":%s,"position":%s,"rotation":%s,"axis":%s,"candidates":[%s],"chosen":%d,'
         b'"selected_by":"%s","covariance":%s,"reprojection_px":%s,"error":%s,'
         b'"n_landmarks":%d,"triple":[%d,%d,%d],"runner_up_px":%s,"global_start":%s')
_SEL = {k: v.encode() for k, v in SELECTED_BY_NAME.items()}


def json_from_rows(out: np.ndarray, k: int) -> list:
    """The JSON text of Solution.to_dict() of every row (without the closing brace, so
    that id and line can follow), each numeric block serialised once for all rows; an
    array with a non-finite entry is null, as in Solution.to_dict."""
    n = len(out)
    fin = np.isfinite
    okv = out[:, sn.O_OK] != 0
    R = out[:, sn.O_R:sn.O_R + 9].reshape(n, 3, 3)
    Cc = out[:, sn.O_C:sn.O_C + 3]
    cov = out[:, sn.O_COV:sn.O_COV + 36].reshape(n, 6, 6)
    fR = okv & fin(R).all(axis=(1, 2))
    tR = _row_texts(R, fR)
    tax = _row_texts(R[:, 2], fR)
    tC = _row_texts(Cc, okv & fin(Cc).all(axis=1))
    tcov = _row_texts(cov, okv & fin(cov).all(axis=(1, 2)))
    trms = _row_texts(out[:, sn.O_RMS], okv & fin(out[:, sn.O_RMS]))
    trun = _row_texts(out[:, sn.O_RUNNER])
    valid = out[:, sn.O_CVALID:sn.O_CVALID + 4] != 0
    vi, vj = np.nonzero(valid)                    # only the real roots are written
    cp = out[:, sn.O_CPOS:sn.O_CPOS + 12].reshape(n, 4, 3)[vi, vj]
    cr = out[:, sn.O_CROT:sn.O_CROT + 36].reshape(n, 4, 3, 3)[vi, vj]
    ca = out[:, sn.O_CAXIS:sn.O_CAXIS + 12].reshape(n, 4, 3)[vi, vj]
    cd = out[:, sn.O_CDIST:sn.O_CDIST + 12].reshape(n, 4, 3)[vi, vj]
    tcp = _row_texts(cp, fin(cp).all(axis=1)) if len(vi) else []
    tcr = _row_texts(cr, fin(cr).all(axis=(1, 2))) if len(vi) else []
    tca = _row_texts(ca, fin(ca).all(axis=1)) if len(vi) else []
    tcd = _row_texts(cd, fin(cd).all(axis=1)) if len(vi) else []
    tce = _row_texts(out[:, sn.O_CREPROJ:sn.O_CREPROJ + 4][vi, vj]) if len(vi) else []
    with np.errstate(invalid="ignore"):                  # (RMS columns may be NaN)
        head = out[:, :sn.O_TRI + 3].astype(int).tolist()
    vl = valid.tolist()
    res = []
    q = 0                                         # index over the real roots
    for i in range(n):
        h = head[i]
        cands = []
        chosen_row, chosen = h[sn.O_CHOSEN], -1
        for j in range(4):
            if vl[i][j]:
                if j == chosen_row:
                    chosen = len(cands)
                cands.append(_CAND % (tcp[q], tcr[q], tca[q], tcd[q], tce[q]))
                q += 1
        okb = h[sn.O_OK] != 0
        err = b'""' if okb else orjson.dumps(sn.error_text(h[sn.O_ERR], h[sn.O_NCAND]))
        res.append(_HEAD % (b"true" if okb else b"false", tC[i], tR[i], tax[i],
                            b",".join(cands), chosen, _SEL[h[sn.O_SEL]], tcov[i], trms[i],
                            err, k, h[sn.O_TRI], h[sn.O_TRI + 1], h[sn.O_TRI + 2], trun[i],
                            b"true" if h[sn.O_GLOBAL] else b"false"))
    return res


def _prior_row(prior: Optional[dict]) -> np.ndarray:
    r = np.full(14, np.nan)
    prior = prior or {}
    if "position" in prior:
        r[:3] = prior["position"]
    if "rotation" in prior:
        r[3:12] = prior["rotation"].reshape(9)
    r[12] = prior.get("sigma_mm", DEFAULT_PRIOR_SIGMA_MM)
    r[13] = np.deg2rad(prior.get("sigma_deg", DEFAULT_PRIOR_SIGMA_DEG))
    return r


def _batch_points(items, k, objs, results):
    """Convert the world / pixel lists of a group of k-landmark lines to arrays: one
    numpy conversion for all when they are all numbers of the right shape (numpy's dtype
    kind f or i: no strings, nulls or objects; booleans were excluded by the token test),
    else line by line with the exact checks (bad lines get their error)."""
    raw = [it for it in items if isinstance(it[3], list)]
    if raw:
        try:
            Wa = np.array([it[3] for it in raw])
            Pa = np.array([it[4] for it in raw])
            fast = (Wa.dtype.kind in "fi" and Pa.dtype.kind in "fi"
                    and Wa.shape == (len(raw), k, 3) and Pa.shape == (len(raw), k, 2))
        except (ValueError, TypeError, OverflowError):
            fast = False
        if fast:
            Wa, Pa = Wa.astype(float, copy=False), Pa.astype(float, copy=False)
            for j, it in enumerate(raw):
                it[3], it[4] = Wa[j], Pa[j]
        else:
            keep = []
            for it in items:
                if isinstance(it[3], list):
                    obj = objs[it[0]]
                    try:
                        it[3] = _points(obj, "world", 3, True)
                        it[4] = _points(obj, "pixels", 2, True)
                    except LineError as e:
                        results[it[0]] = {"ok": False, "error": str(e)}
                        continue
                keep.append(it)
            items = keep
    return items


def solve_lines(lines, base, sigma_px, refine, cache, fn=None):
    """Answers for a batch of input lines (bytes or str, blank lines excluded): per line
    a dict, or (batched native path) the JSON text of the dict without its closing
    brace.  Returns (answers, ids, stop): ids[i] is the line's "id" value or a marker
    for none; a line that is not UTF-8 stops the batch there (``stop`` = (its index,
    NotUTF8)) and the answers are those of the lines before it."""
    results: list = []
    objs: list = []
    groups: dict[int, list] = {}
    stop = None
    for i, line in enumerate(lines):
        try:
            obj, res = _parse(line, base, cache, deferred=fn is not None)
        except NotUTF8 as e:
            stop = (i, e)
            break
        objs.append(obj)
        results.append(None)
        if isinstance(res, dict):
            results[i] = res
            continue
        intr, cam, w, p, prior = res
        k = len(w)
        if fn is None or len(p) != k or k < 3:
            if isinstance(w, list):
                try:
                    w, p = _points(obj, "world", 3, True), _points(obj, "pixels", 2, True)
                except LineError as e:
                    results[i] = {"ok": False, "error": str(e)}
                    continue
            results[i] = solve(intr, w, p, prior=prior, sigma_px=sigma_px,
                               refine=refine).to_dict()
            continue
        groups.setdefault(k, []).append([i, intr, cam, w, p, prior])
    for k, items in groups.items():
        items = _batch_points(items, k, objs, results)
        if not items:
            continue
        W = np.ascontiguousarray(np.stack([it[3] for it in items]))
        P = np.ascontiguousarray(np.stack([it[4] for it in items]))
        cams = np.ascontiguousarray(np.stack([it[2] for it in items]))
        pr = None
        if any(it[5] is not None for it in items):
            pr = np.stack([_prior_row(it[5]) for it in items])
        out = sn.solve_rows(fn, cams, W, P, pr, sigma_px, refine)
        sn.finish_fallbacks(out, W, P, lambda j: items[j][1], pr, sigma_px, refine, 1.5)
        for it, d in zip(items, json_from_rows(out, k)):
            results[it[0]] = d
    ids = [obj["id"] if obj is not None and "id" in obj else NO_ID for obj in objs]
    return results, ids, stop


# --------------------------------------------------------------------- stream
def _chunks(stream):
    read = getattr(stream, "read1", stream.read)
    while True:
        b = read(CHUNK)
        if not b:
            return
        yield b


def run(args) -> int:
    base = None
    if args.intrinsics:
        try:
            base = _intr.load(args.intrinsics)
        except _intr.IntrinsicsError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    name = "<stdin>" if args.input == "-" else args.input
    if args.input == "-":
        stream = sys.stdin.buffer
    else:
        try:
            stream = open(args.input, "rb")
        except OSError as e:
            print(f"error: cannot open {args.input}: {e.strerror}", file=sys.stderr)
            return 1
    fn = gn_native.kernel()
    out = sys.stdout.buffer
    cache: dict = {}
    n = bad = 0
    lineno = 0
    tail = b""
    rc = 0
    try:
        for chunk in _chunks(stream):
            data = tail + chunk
            parts = data.split(b"\n")
            tail = parts.pop()
            rc, n_, bad_, lineno = _answer(parts, lineno, name, out, base, args, cache, fn)
            n, bad = n + n_, bad + bad_
            if rc:
                break
        if not rc and tail:
            rc, n_, bad_, lineno = _answer([tail], lineno, name, out, base, args, cache, fn)
            n, bad = n + n_, bad + bad_
    except OSError as e:
        if isinstance(e, BrokenPipeError):
            _quiet_stdout()
            return 1
        print(f"error: reading {name}: {e.strerror or e}", file=sys.stderr)
        return 1
    finally:
        if stream is not sys.stdin.buffer:
            stream.close()
    if bad:
        print(f"{bad} of {n} lines gave no pose", file=sys.stderr)
    return rc


def _quiet_stdout():
    """After a broken pipe: point stdout at /dev/null so the exit flush stays silent."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except OSError:
        pass


def _answer(parts, lineno, name, out, base, args, cache, fn):
    """Solve and write the complete lines ``parts``; returns (rc, lines, bad, lineno).
    A line that is not UTF-8 stops the stream (exit 2) after the lines before it."""
    lines, numbers = [], []
    for raw in parts:
        lineno += 1
        if raw.strip():
            lines.append(raw)
            numbers.append(lineno)
    res, ids, stop = solve_lines(lines, base, args.sigma_px, not args.no_refine, cache, fn)
    bad = 0
    buf = []
    dumps = orjson.dumps
    for d, ln, ident in zip(res, numbers, ids):
        if isinstance(d, dict):
            if ident is not NO_ID:
                d["id"] = ident
            d["line"] = ln
            bad += not d["ok"]
            buf.append(dumps(d, option=_OPT))
        else:
            bad += d[6] != 116                          # b'{"ok":t...'
            tail = b',"line":%d}' % ln
            if ident is not NO_ID:
                tail = b',"id":' + dumps(ident) + tail
            buf.append(d + tail)
    if buf:
        buf.append(b"")
        out.write(b"\n".join(buf))
        out.flush()
    if stop is not None:
        print(f"error: {name}:{numbers[stop[0]]}: {stop[1]}; the input must be JSON lines",
              file=sys.stderr)
        return 2, len(res), bad, lineno
    return 0, len(lines), bad, lineno


def register(subparsers) -> None:
    p = subparsers.add_parser("solve", help="camera pose from landmark pixels (JSON lines)",
                              description=DESCRIPTION, epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", nargs="?", default="-", help="JSON-lines file (default: stdin)")
    p.add_argument("--intrinsics", metavar="JSON",
                   help="intrinsics file (fields of host.localizer.intrinsics.Intrinsics)")
    p.add_argument("--sigma-px", type=cliargs.positive_float, default=1.0,
                   help="pixel noise std (> 0) used to scale the covariance (default 1.0)")
    p.add_argument("--no-refine", action="store_true",
                   help="skip the least-squares refinement with 4+ landmarks")
    p.set_defaults(func=run)
