"""Ground station: MAVLink client (station.py), live view (display.py), mission files
(missions/), tlog plots (plots.py), and its command line (cli.py, ``python -m ground``)."""
