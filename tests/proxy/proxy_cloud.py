"""The cloud side of an integration test: the real proxy, a planner and PD controllers on DDS.

Everything talks over rclpy on Fast DDS on loopback (tests/conftest.py confines it
to 127.0.0.1); each role is a node of its own, as separate pods would be.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any

from proxy_helpers import fly, wait_until
from proxy_pd_controller import PdController

from cnmpc_fleet.ros.fleet_msgs import Assignment, ControllerAssignment, LinkState
from cnmpc_fleet.ros.transport import LATCHED, Transport, open_transport
from sim.runner import SwarmRunner
from udp_proxy.link_state import Address
from udp_proxy.proxy import Proxy
from udp_proxy.settings import ProxySettings

FLEET = "test-fleet"


def proxy_settings(**overrides: Any) -> ProxySettings:
    """Settings for a test proxy: loopback, ports chosen by the kernel."""
    base = ProxySettings(
        listen=("127.0.0.1", 0), key_file=None, metrics=("127.0.0.1", 0), fleet=FLEET
    )
    return dataclasses.replace(base, **overrides)


class Cloud:
    """A proxy, an assignment publisher and any number of PD controllers."""

    def __init__(self, key: bytes, **settings: Any) -> None:
        self._transports: list[Transport] = []
        self.proxy = Proxy(proxy_settings(**settings), key, self._open("test_proxy")).start()
        self._planner = self._open("test_planner")
        self._assignments = self._planner.publisher("/fleet/assignment", Assignment, LATCHED)
        self._controllers = self._open("test_controllers")
        self.controllers: list[PdController] = []
        self.links: list[LinkState] = []

    def _open(self, name: str) -> Transport:
        transport = open_transport(name)
        self._transports.append(transport)
        return transport

    @property
    def address(self) -> Address:
        """Return where agents send."""
        return self.proxy.address

    @property
    def metrics(self) -> Address:
        """Return the proxy's HTTP endpoint."""
        address = self.proxy.metrics_address
        assert address is not None
        return address

    def controller(
        self, name: str, generation: int, agents: Iterable[int], paused: bool = False
    ) -> PdController:
        """Start a PD controller node acting as ``name`` at ``generation``."""
        controller = PdController(self._controllers, name, generation, agents, paused=paused)
        self.controllers.append(controller)
        return controller

    def watch_links(self, agent_id: int) -> None:
        """Collect the LinkState messages of one agent in ``links``."""
        self._planner.subscribe(f"/uav{agent_id}/link", LinkState, self.links.append)

    def assign(self, generation: int, owners: dict[str, tuple[list[int], int]]) -> None:
        """Publish an assignment (latched) and wait until the proxy has taken it."""
        self._assignments.publish(
            Assignment(
                generation=generation,
                fleet=FLEET,
                controllers=[
                    ControllerAssignment(name, agents, controller_generation)
                    for name, (agents, controller_generation) in owners.items()
                ],
            )
        )
        wait_until(
            lambda: self.proxy.snapshot().assignment_generation == generation,
            f"the proxy to take assignment {generation}",
        )

    def connect(self, runner: SwarmRunner) -> None:
        """Step the (still disarmed) agents until the proxy has heard each of them and DDS
        discovery matched every controller: a hello lost on an impaired link is then made
        up for by the next odometry."""
        ids = set(runner.agents)

        def ready() -> bool:
            heard = {link.agent_id for link in self.proxy.snapshot().links}
            if ids <= heard and all(c.connected() for c in self.controllers):
                return True
            fly(runner, 0.02, wait=False)
            return False

        wait_until(ready, "the proxy to hear the agents and discovery to match")

    def close(self) -> None:
        """Stop the proxy and close every node."""
        self.proxy.close()
        for transport in reversed(self._transports):
            transport.close()
