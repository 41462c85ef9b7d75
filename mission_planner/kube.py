"""The planner's only Kubernetes calls: read one Fleet, and set its ``spec.agents``."""

from __future__ import annotations

from typing import Any, cast

from kubernetes import client
from kubernetes.client.exceptions import ApiException

from cnmpc_fleet.contracts import API_GROUP as GROUP
from cnmpc_fleet.contracts import API_VERSION as VERSION
from cnmpc_fleet.contracts import MISSION_ANNOTATION, PLURAL

__all__ = ["MISSION_ANNOTATION", "FleetClient"]
FIELD_MANAGER = "cnmpc-fleet-planner"


class FleetClient:
    """One Fleet, by namespace and name."""

    def __init__(self, namespace: str, name: str, api_client: client.ApiClient | None = None):
        self.namespace, self.name = namespace, name
        self._custom = client.CustomObjectsApi(api_client or client.ApiClient())

    def get(self) -> dict[str, Any] | None:
        """Return the Fleet (camelCase JSON), or None if it does not exist."""
        try:
            found = self._custom.get_namespaced_custom_object(
                GROUP, VERSION, self.namespace, PLURAL, self.name
            )
        except ApiException as error:
            if error.status == 404:
                return None
            raise
        return cast(dict[str, Any], found)

    def set_agents(self, agents: int) -> None:
        """Merge-patch ``spec.agents``; the apiserver's schema has the last word on the value."""
        self._patch({"spec": {"agents": agents}})

    def set_mission_state(self, text: str) -> None:
        """Merge-patch the mission annotation."""
        self._patch({"metadata": {"annotations": {MISSION_ANNOTATION: text}}})

    def _patch(self, body: dict[str, Any]) -> None:
        self._custom.patch_namespaced_custom_object(
            GROUP, VERSION, self.namespace, PLURAL, self.name, body, field_manager=FIELD_MANAGER
        )
