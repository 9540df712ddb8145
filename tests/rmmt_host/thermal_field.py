"""A small rack-row room and a thermal field with hot spots placed on purpose,
for the map and report tests (an in-test builder until layout files exist)."""
import numpy as np

from host.rmmt.thermal import LEVELS, Rack, Room, Scan

# rows 0-1 aisle, 2 rack row A (fronts face north, row 1 is its cold aisle),
# 3-4 hot aisle, 5 rack row B (fronts face south, row 6 cold aisle), 6-7 aisle
ROWS, COLS = 8, 12
RACK_COLS = range(2, 10)


def room() -> Room:
    free = np.ones((ROWS, COLS), bool)
    racks = []
    for name, r, front in (("A", 2, 90), ("B", 5, 270)):
        for i, c in enumerate(RACK_COLS):
            free[r, c] = False
            racks.append(Rack(f"{name}{i + 1:02d}", [(r, c)], front, name))
    return Room(free, racks)


def base_temp(r, c, k):
    """Cold aisles ~19-24 C rising with height, hot aisle ~33-38 C, left warmer."""
    left = 1.5 * (COLS - 1 - c) / (COLS - 1)
    if r in (3, 4):
        return 33.0 + 0.6 * k + left
    return 19.0 + 0.5 * k + left


# (rack row, rack index, level) -> inlet temperature
HOT = {("A", 2, 5): 28.5, ("A", 2, 6): 30.0, ("A", 3, 6): 29.0,      # spot 1: A03/A04, 5.5-6.5 ft
       ("B", 6, 7): 33.5}                                              # spot 2: B07 at 7.5 ft
COLD = {("B", 0, 0): 16.5}                                             # over-cooled, not hot


def scan(missing=(), open_tc=()) -> tuple[Room, Scan]:
    rm = room()
    s = Scan()
    rng = np.random.default_rng(5)
    for r in range(ROWS):
        for c in range(COLS):
            if not rm.free[r, c] or (r, c) in missing:
                continue
            t = np.array([[[base_temp(r, c, k) for _ in range(3)] for _ in range(3)]
                          for k in range(LEVELS)]) + rng.normal(0, 0.05, (LEVELS, 3, 3))
            for (row, i, k), v in {**HOT, **COLD}.items():
                inlet_r = 1 if row == "A" else 6
                if (r, c) == (inlet_r, RACK_COLS[i]):
                    t[k] = v + rng.normal(0, 0.05, (3, 3))
            valid = np.ones(t.shape, bool)
            for tile, k, sr, sc in open_tc:
                if tile == (r, c):
                    valid[k, sr, sc] = False
                    t[k, sr, sc] = -9999.0        # what an open thermocouple might read
            s.add((r, c), t, valid)
    return rm, s
