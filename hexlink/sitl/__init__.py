"""The SITL pairs: hexlink's simulator and a flight controller as OS processes, started, watched and stopped
together (``processes``), for each firmware of the registry (``firmwares``: hexlink's own ``pair``, a real
ArduCopter in ``ardupilot``), their options declared once (``options``), the `hexlink sitl` launcher
(``launcher``), the fault-injecting relay (``relay``) and the report of a flight from its logs (``report``)."""
