"""Simulated RMMT hardware (thesis Ch. 5): the MMT cart and its 72 thermocouples in a
data-centre thermal field built from a layout, the interface box (SCPI on a pty), the
data board's CAN I/O node (SLCAN adapter on a pty, or a python-can virtual bus), an
independent quadrature decoder and IBM's software's view of the pulses.

``python -m sim.rmmt --help``; ``python -m sim.rmmt.demo`` runs the scripted scan
(``make demo-rmmt``). See docs/rmmt.md.
"""
