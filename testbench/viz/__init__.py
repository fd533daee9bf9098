"""Foxglove: the log's well-known topics (``topics``), a layout for a run (``layout``) and the live
view of a run over the Foxglove WebSocket protocol (``live``).  The message types are the
Foxglove SDK's own (``foxglove.messages``), protobuf-encoded with the schemas it publishes."""
