"""Setting node parameters at run time, through each node's own SetParameters service."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from face_retarget.testing.observer import spin_pause
from face_retarget.testing.waiting import wait_until

if TYPE_CHECKING:
    from rclpy.client import Client
    from rclpy.executors import Executor
    from rclpy.node import Node


class ParameterClient:
    """SetParameters calls from an observer node to the nodes under `namespace`.

    With an `executor` the waits spin it; without, something else spins the node (a
    background observer) and the waits only poll.
    """

    def __init__(self, node: Node, executor: Executor | None, namespace: str = '/face',
                 timeout: float = 30.0) -> None:
        self.node = node
        self._pause = time.sleep if executor is None else spin_pause(executor)
        self.namespace, self.timeout = namespace.rstrip('/'), timeout
        self._clients: dict[str, Client] = {}

    def set(self, target: str, **values: Any) -> list[Any]:
        """The SetParametersResult of each value (one call, in keyword order); RuntimeError
        when the node offers no service or does not answer within the timeout."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        if target not in self._clients:
            self._clients[target] = self.node.create_client(
                SetParameters, f'{self.namespace}/{target}/set_parameters')
        client = self._clients[target]
        if not wait_until(client.service_is_ready, self.timeout, pause=self._pause):
            raise RuntimeError(f'{target}: no set_parameters service')
        request = SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()
                        for name, value in values.items()])
        future = client.call_async(request)
        if not wait_until(future.done, self.timeout, pause=self._pause):
            raise RuntimeError(f'{target}: set_parameters did not answer')
        results: list[Any] = future.result().results
        return results

    def set_all(self, target: str, **values: Any) -> None:
        """Set every value or raise RuntimeError with the node's reasons."""
        refused = [f'{name}: {r.reason}' for name, r in zip(values, self.set(target, **values))
                   if not r.successful]
        if refused:
            raise RuntimeError(f'{target} refused ' + '; '.join(refused))
