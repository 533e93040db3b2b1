from sb3_hmp.hmp.hmp import HMP
from sb3_hmp.hmp.policies import HMPPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["HMP", "HMPPolicy", "MlpPolicy", "MultiInputPolicy"]
