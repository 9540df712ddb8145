"""The RMMT host side (Ch. 5.4, 6.3): coverage planning for the autonomous scan
(:mod:`coverage`, bounds in :mod:`bounds`), thermal maps and the ASHRAE report
(:mod:`thermal`, :mod:`report`). See docs/rmmt_host.md."""
