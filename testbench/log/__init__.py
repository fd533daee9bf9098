"""The MCAP run log: its contract, how it is written, and how it is read back.

- ``contract``: the contract's version, the topics' schemas, how a reader finds the arm;
- ``rows``: the per-step JSON messages and their formatting;
- ``logger``: ``McapLogger``, the master observer that writes a run's log;
- ``writer``: a lean MCAP writer (from the specification); ``worker``: the same, in a child process;
- ``index``: fast reading of selected topics, every chunk's CRC checked;
- ``recorded``: ``RecordedRun``, a run read back (what user tests and the pytest fixture use).

Only the contract is re-exported here: the package is imported by the writer's child process,
which needs none of the rest.
"""

from .contract import (
    CONTRACT_VERSION,
    PROFILE,
    SCHEMAS,
    arm_of,
    joint_state_topic,
    meta_json,
    stiffness_output,
    stiffness_topic,
)

__all__ = [
    "CONTRACT_VERSION",
    "PROFILE",
    "SCHEMAS",
    "arm_of",
    "joint_state_topic",
    "meta_json",
    "stiffness_output",
    "stiffness_topic",
]
