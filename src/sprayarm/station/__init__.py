"""The operator station in the browser: the arm live in its tunnel, the control unit, the
jog pad and keys, the host panel with plots and the protocol, served by viser.

    station = Station(StationConfig(out=Path("out")))   # the live controller and its rules
    run_station(host="127.0.0.1", port=8080, out=Path("out"), token=None, replay=None)
"""

from sprayarm.station.server import Frame, ProtocolLine, Station, StationConfig

__all__ = ["Frame", "ProtocolLine", "Station", "StationConfig"]
