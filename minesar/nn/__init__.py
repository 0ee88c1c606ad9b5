"""minesar/nn: torch modules (gated MLP, actor-critic, ICM), observation normaliser, policy files."""
from minesar.nn.icm import ICM
from minesar.nn.networks import VALUE_HEADS, ActorCritic, GatedMLP
from minesar.nn.normalizer import RunningMeanStd
from minesar.nn.policy import POLICY_FORMAT_VERSION, Policy, load_policy, make_policy_state, save_policy

__all__ = [
    "ICM",
    "VALUE_HEADS",
    "ActorCritic",
    "GatedMLP",
    "RunningMeanStd",
    "POLICY_FORMAT_VERSION",
    "Policy",
    "load_policy",
    "make_policy_state",
    "save_policy",
]
