"""The robotic thermal scanner's onboard half (RMMT, thesis Ch. 5).

``python -m onboard.rmmt_daq`` is the acquisition daemon: it drives the cart tile by
tile through ``onboard.arcosd``, mimics the cart's encoder pulses (Table 5.1) on the
data board, triggers the MMT interface box and registers the 72 temperatures of each
tile in a durable dataset. Subcommands ``export``, ``send`` and ``info``.

Modules: ``daemon`` (links, LCM, command line), ``scanner`` (the two modes: the cart's
pose, the open scan, what each command does) with its parts ``intake`` (refusals, the
queue, one command at a time), ``cart_moves`` (tile moves, turns, nudges, obstacles) and
``acquisition`` (settle, trigger, read, register), ``tile_steps``, ``settings`` and
``failures``; ``motion`` (straight runs and spins on odometry) and ``motion_out`` (its
commands to arcosd), ``mimicker`` and ``pulses`` (cycles, one board command per
movement), ``floor`` (tiles, anchor, the cart's offset), ``commands`` (operator commands
and their acceptance), ``status``, ``tasks`` (generator tasks on the select loop),
``export``, ``send``; the dataset (SQLite) is ``mrobot_common.rmmt_dataset``.
Drivers: ``onboard.drivers.mmt_box``, ``onboard.drivers.dio_board`` (+ ``dio_can``,
``dio_nidaq``). See docs/rmmt.md.
"""
