"""The pulse requirements the simulated box checks, and how a run fails on them.

IBM's software tolerates neither a lost edge nor a count that arrives late, so a run of
the simulator (``python -m sim.rmmt``), the demo and the load benchmark fail loudly
(exit :data:`EXIT_REQUIREMENT`, a message naming the requirement) when:

* the phase error between A and B reaches 45 degrees (thesis Ch. 5.3.2: "phase error
  with the two signals should be less than 45 degrees");
* the counts the box latched at a scan are not a whole number of Table 5.1 movements
  since the scan before (a lost or late edge: 581 instead of 582), or (where the
  daemon's dataset is known) differ from what the mimicker generated;
* an illegal quadrature transition was seen (both lines of a wheel changed at once);
* the data board ran dry during a movement (an underrun).
"""
from __future__ import annotations

PHASE_LIMIT_DEG = 45.0
EXIT_REQUIREMENT = 3
CYCLES_TILE, CYCLES_QUARTER = 582, 810


def table_movements(dl_x4: int, dr_x4: int, max_tiles: int = 30) -> bool:
    """Whether x4 count changes (CW positive) are a whole number of Table 5.1 movements:
    ``t`` tiles on both wheels plus whole 810-cycle turns on either wheel."""
    if dl_x4 % 4 or dr_x4 % 4:
        return False
    lf, rf = dl_x4 // 4, -dr_x4 // 4                 # forward cycles per wheel
    return any((lf - CYCLES_TILE * t) % CYCLES_QUARTER == 0 and (rf - CYCLES_TILE * t) % CYCLES_QUARTER == 0
               for t in range(-max_tiles, max_tiles + 1))


def count_mismatches(reports) -> list[dict]:
    """Scans whose counts since the previous scan are not Table 5.1 movements."""
    bad, prev = [], (0, 0)
    for r in reports:
        c = tuple(r["counts"])
        if not table_movements(c[0] - prev[0], c[1] - prev[1]):
            bad.append({"scan": r["scan"], "counts": list(c), "previous": list(prev)})
        prev = c
    return bad


def failures(summary: dict, dataset_mismatches: int = 0) -> list[str]:
    """Every requirement a run's summary (``SimRmmt.summary()``) breaks, in words."""
    out = []
    dec = summary["decoder"]
    phase = max(dec["left"]["max_phase_error_deg"], dec["right"]["max_phase_error_deg"])
    if phase >= PHASE_LIMIT_DEG:
        out.append(f"phase error {phase:.1f} deg: the A/B phase error must be less than "
                   f"{PHASE_LIMIT_DEG:g} deg (thesis Ch. 5.3.2)")
    mism = summary.get("count_mismatches", [])
    if mism:
        m = mism[0]
        out.append(f"{len(mism)} scan(s) with counts that are not whole Table 5.1 movements "
                   f"(first: scan {m['scan']}, counts {m['counts'][0]},{m['counts'][1]} after "
                   f"{m['previous'][0]},{m['previous'][1]}): every movement must reach the box "
                   "exactly, before the trigger")
    if dataset_mismatches:
        out.append(f"{dataset_mismatches} sample(s) where the box's counts differ from the "
                   "cycles the mimicker generated: the counts must match")
    illegal = dec["left"]["illegal"] + dec["right"]["illegal"]
    if illegal:
        out.append(f"{illegal} illegal quadrature transition(s) (left {dec['left']['illegal']}, "
                   f"right {dec['right']['illegal']}): every edge must change one line")
    if summary.get("underruns", 0):
        out.append(f"{summary['underruns']} data-board underrun(s) during movements (at "
                   f"{summary.get('underrun_at', [])[:5]} s): the pulse stream must not run dry")
    return out
