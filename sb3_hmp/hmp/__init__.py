from sb3_hmp.hmp.hmp import HMP
from sb3_hmp.hmp.policies import CnnPolicy, HMPPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["HMP", "CnnPolicy", "HMPPolicy", "MlpPolicy", "MultiInputPolicy"]
