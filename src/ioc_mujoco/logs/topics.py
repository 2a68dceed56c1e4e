"""The MCAP topics of a run: which arrays of a Result each message field carries.

One table serves the writer (arrays -> messages) and the reader (messages -> arrays), so the two
cannot drift apart. Field values are per-joint arrays: ``(array name, trailing index)``.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import UserError

TF_TOPIC = "/tf"
CONTACTS_TOPIC = "/arm/contacts"  # ioc_mujoco.Contacts, only at steps with contacts
TF_EVERY = 10  # /tf at 100 Hz: Foxglove's 3D panel needs no more, and it is 3 messages a sample


def steps_per_sample(rate: float | None, period: float, name: str = "rate") -> int:
    """Every how many control steps a log at ``rate`` Hz keeps one (None: every step).

    Shared by the MCAP decimation and the Rerun envelopes; a rate that is not a positive,
    finite number of Hz is bad input.
    """
    if rate is None:
        return 1
    if not 0 < rate < float("inf"):
        raise UserError(f"{name}: must be a positive number of Hz, not {rate:g}")
    return max(1, int(round(1.0 / (rate * period))))


@dataclass(frozen=True)
class Topic:
    name: str
    message: str  # ioc_mujoco.<message>
    fields: dict[str, tuple[str, tuple[int, ...]]]
    controlled_only: bool = False  # only rows where a torque was applied (not the final state)


# Every run's topics: the plant's state with the commanded torque, and the reference
ARM_TOPICS: tuple[Topic, ...] = (
    Topic(
        "/arm/joint_state",
        "JointState",
        {"position": ("q", ()), "velocity": ("dq", ()), "effort": ("u", ())},
    ),
    Topic("/arm/reference", "JointPair", {"position": ("q_ref", ()), "velocity": ("dq_ref", ())}),
)
# The neural controller's own columns (control.neural): its identifier and Theorem 1's terms
NEURAL_TOPICS: tuple[Topic, ...] = (
    Topic(
        "/identifier/prediction",
        "JointPair",
        {"position": ("xhat", (0,)), "velocity": ("xhat", (1,))},
    ),
    Topic(
        "/identifier/error",
        "JointPair",
        {"position": ("ident_error", (0,)), "velocity": ("ident_error", (1,))},
    ),
    Topic(
        "/identifier/weights",
        "NeuronWeights",
        {f"w{j + 1}_{k + 1}": ("weights", (j, k)) for j in range(2) for k in range(2)},
    ),
    Topic(
        "/identifier/covariance",
        "Covariance",
        {"trace1": ("ptrace", (0,)), "trace2": ("ptrace", (1,))},
    ),
    Topic(
        "/controller/cost",
        "CostTerms",
        {
            "V": ("V", ()),
            "dV": ("dV", ()),
            "yu": ("yu", ()),
            "l": ("l", ()),
            "condition10_held": ("held", ()),
        },
        controlled_only=True,
    ),
)
TOPICS = ARM_TOPICS + NEURAL_TOPICS

# What the controller read: the state with sensor noise, or through a signal chain
MEASUREMENT = Topic(
    "/arm/measurement", "JointPair", {"position": ("q_meas", ()), "velocity": ("dq_meas", ())}
)
# With a signal chain: the torque that reached the joints (/arm/joint_state's effort is the
# controller's command)
APPLIED = Topic(
    "/arm/applied_torque", "JointEffort", {"effort": ("u_applied", ())}, controlled_only=True
)


def field_values(arrays: dict, spec: tuple[str, tuple[int, ...]]):
    """The (S, n) array behind one message field."""
    name, index = spec
    arr = arrays[name]
    return arr[(slice(None), slice(None)) + index] if index else arr
