"""Thermal-scanner (RMMT, thesis Ch. 5) data acquisition: reserved, not built yet.

This package is where the onboard side of the robotic thermal scanner goes: the
MMT interface-box link, the data-acquisition trigger pulse, the tile-by-tile
acquisition loop and the encoder-pulse mimicker of Table 5.1 (582 quadrature
cycles per tile, 810 for a 90-degree turn on one wheel).

What exists today is only the message layer it will speak: the types
``daq_status_t``, ``tile_sample_t`` (72 temperatures, tile, heading) and
``encoder_pulse_t`` in ``lcmtypes/``, and the channels ``R{id}_DAQ_STATUS``,
``R{id}_TILE_SAMPLE`` and ``R{id}_ENCODER_PULSES`` in ``mrobot_common.channels``,
whose owner is this package. There is no daemon here yet, so nothing in the
launcher's table starts one.
"""
