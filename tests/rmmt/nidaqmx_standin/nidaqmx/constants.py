"""``nidaqmx.constants`` of the stand-in: the enum the NI back end uses."""
from enum import Enum


class LineGrouping(Enum):
    CHAN_PER_LINE = 0
    CHAN_FOR_ALL_LINES = 1
