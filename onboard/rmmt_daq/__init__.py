"""The robotic thermal scanner's onboard half (RMMT, thesis Ch. 5).

``python -m onboard.rmmt_daq`` is the acquisition daemon: it drives the cart tile by
tile through ``onboard.arcosd``, mimics the cart's encoder pulses (Table 5.1) on the
data board, triggers the MMT interface box and registers the 72 temperatures of each
tile in a durable dataset. Subcommands ``export``, ``send`` and ``info``.

Modules: ``daemon`` (links, LCM, command line), ``scanner`` (the two modes, one command
at a time), ``motion`` (straight runs and spins on odometry), ``mimicker`` and
``pulses`` (cycles, one board command per movement), ``floor`` (tiles, anchor, the cart's offset),
``commands`` (operator commands and their acceptance), ``dataset`` (SQLite),
``status``, ``tasks`` (generator tasks on the select loop), ``export``, ``send``.
Drivers: ``onboard.drivers.mmt_box``, ``onboard.drivers.dio_board`` (+ ``dio_can``,
``dio_nidaq``). See docs/rmmt.md.
"""
