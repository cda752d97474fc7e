"""The policy server (``dcvla serve``): a trained run behind openpi's websocket policy protocol.

RoboCasa (its own Python environment) and real robots drive a policy through it, with
``openpi_client.websocket_client_policy.WebsocketClientPolicy`` unchanged or with
:class:`framework.serving.client.PolicyClient`. Full description: ``docs/serving.md``.

Wire format: websocket binary messages of msgpack with numpy arrays as openpi encodes them
(:mod:`framework.serving.codec`). Right after a connection opens, the server sends the packed metadata
(:meth:`framework.serving.spec.ServingSpec.metadata`: protocol and version, run, method, checkpoint,
``action_horizon`` H, ``action_dim`` A, ``state_dim`` S, ``cameras``, ``camera_aliases``, ``image_size``
``[H, W]``, ``needs_demo``, ``demo_mode``, ``demo_num_frames``, ``demo_image_size``, ``demo_camera``,
``demo_cameras`` (``data.demo_cameras``), ``max_batch``). Then
each request is one packed dict answered by one packed dict; a rejected request is answered by a plain
text message (``"invalid request: <field>: <what was expected>"``, openpi's client raises it as a
``RuntimeError``), changes nothing, and the connection stays open.

Requests (one episode per connection at a time):

- **reset**: ``{"reset": True, "prompt": str, "task": str (optional), "demo": (T, H, W, 3) uint8 or
  {camera: video} (methods with a demo), "episode_length": int (optional), "seed": int (optional)}``. Of
  several views the server keeps the task's demo camera (``demo_cameras`` of ``task``, else of ``prompt``,
  else ``demo_camera``). The demo is sampled as training samples it (``demo_num_frames`` uniform frames at
  ``demo_image_size``) and encoded once, here; steps never carry it. Answer: ``{"reset": True, "episode":
  n, "step": 0, "demo_frames": T', "demo_ignored": bool, "demo_camera": str | None, "server_timing":
  {"reset_ms"}}``. A reset may also carry a step's keys; it is then answered with that
  step's reply plus the reset keys.
- **step**: ``{"images": {camera: (H, W, 3) uint8}, "state": (S,) float, "executed": int (optional,
  0..H, default H)}``; cameras by their key or short name (``front`` for ``observation.images.front``).
  Answer: ``{"actions": (H, A) float32, "step": t, "server_timing": {"infer_ms", "queue_ms",
  "batch_size", "total_ms"}}``; the episode step ``t`` then advances by ``executed``.

Steps of all connections are batched (:mod:`framework.serving.batcher`); each episode has its own noise
generator, so batching never changes its actions.
"""

from framework.serving.spec import PROTOCOL, PROTOCOL_VERSION, ProtocolError, ServingSpec

__all__ = ["PROTOCOL", "PROTOCOL_VERSION", "ProtocolError", "ServingSpec"]
