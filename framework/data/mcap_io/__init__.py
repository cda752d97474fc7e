"""MCAP recordings in and out of LeRobot v3.0 datasets (``dcvla data import-mcap`` / ``export-mcap``).

Modules: ``mapping`` (the strict map file), ``messages`` (reading and decoding JSON / ROS 2 cdr messages),
``signals`` (values out of messages), ``resample`` (the fps grid), ``importer``, ``schemas`` (the Foxglove
JSON schemas written), ``exporter``, ``cli``. Needs the ``mcap`` extra (``pip install 'dcvla[mcap]'``).
"""
