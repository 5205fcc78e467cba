"""Vehicles implemented by MAVSDK, for tests and benchmarks: an independent vehicle side.

`MavsdkVehicles.create(ids, loss=...)` starts one `Mavsdk` instance per system id, configured as
an autopilot (it sends its own HEARTBEAT) with a `MissionRawServer`, listening on a free loopback
UDP port; with `loss > 0` (or `relay=True`) each sits behind its own
`rendezvous.testing.relay.LossyRelay`, whose loss may be changed while it runs.
`connections` are what a ground station connects to (`udpout:127.0.0.1:PORT`). MAVSDK's vehicle
side re-requests an item 0.5 s after the last message it received and does not repeat its final
MISSION_ACK. Everything stops at the end of the `with` block (relays also after `max_seconds`).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from typing import Any

from rendezvous.testing.relay import LossyRelay


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class MavsdkVehicles:
    ids: list[int]
    ports: list[int] = field(default_factory=list)
    relays: list[LossyRelay] = field(default_factory=list)
    _instances: list[Any] = field(default_factory=list)
    _servers: list[Any] = field(default_factory=list)

    @classmethod
    def create(cls, ids: list[int], *, loss: float = 0.0, duplicate: float = 0.0, reorder: float = 0.0,
               seed: int = 0, max_seconds: float = 120.0, relay: bool = False) -> MavsdkVehicles:
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
        from mavsdk.plugins.mission_raw_server import MissionRawServer

        from rendezvous.mav.gcs.mavsdk_backend import quiet_mavsdk

        quiet_mavsdk()
        fleet = cls(ids=list(ids))
        try:
            for k, sysid in enumerate(fleet.ids):
                cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
                cfg.system_id = sysid
                sdk = Mavsdk(cfg)
                fleet._instances.append(sdk)
                for _ in range(5):
                    port = _free_udp_port()
                    if sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS:
                        break
                else:
                    raise RuntimeError("MAVSDK could not bind a loopback UDP port")
                fleet.ports.append(port)
                fleet._servers.append(MissionRawServer(sdk.server_component()))
                if relay or loss > 0 or duplicate > 0 or reorder > 0:
                    fleet.relays.append(LossyRelay(("127.0.0.1", port), loss=loss, duplicate=duplicate,
                                                   reorder=reorder, seed=seed * 100 + k,
                                                   max_seconds=max_seconds).start())
        except BaseException:
            fleet.stop()
            raise
        return fleet

    @property
    def connections(self) -> list[str]:
        if self.relays:
            return [r.connection for r in self.relays]
        return [f"udpout:127.0.0.1:{p}" for p in self.ports]

    def stop(self) -> None:
        for r in self.relays:
            r.stop()
        for sdk in self._instances:
            try:
                sdk.destroy()
            except Exception:
                pass
        self.relays, self._instances, self._servers = [], [], []

    def __enter__(self) -> MavsdkVehicles:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
