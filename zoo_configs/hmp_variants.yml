# Named HMP variants: the paper's studies. A variant <name> is the rl-zoo algorithm hmp_<name>; its keys are merged on
# top of the task's entry in zoo_configs/hmp.yml (policy_kwargs key by key), e.g.
#   python -m sb3_hmp.train --algo hmp_nc2 --env sb3_hmp/dmc-cartpole-swingup-v0 -conf zoo_configs/hmp.yml ...
# writes logs/hmp_nc2/<env>_<id>/. Another file can be selected with $SB3_HMP_VARIANTS.
# Unset spec keys take the paper's standard values: net_arch [200], ELU, learning rate 2e-4 (the algorithm's).

# Mixtures of sections 5.1-5.2 (Figures 3-5) and the baselines they are compared with.
mpo:
  policy_kwargs: {components: MPO}
rhpo:
  policy_kwargs: {components: RHPO}
nc2:
  policy_kwargs: {components: NC2}
nc9:
  policy_kwargs: {components: NC9}
nkcd:
  policy_kwargs: {components: NKCD}
# Figure 5: one random instance per seed ("random:K" draws with the run's seed).
random10:
  policy_kwargs: {components: 'random:10'}

# Single components of Figures 3 and 4.
n:
  policy_kwargs: {components: N}
n0.3:
  policy_kwargs: {components: N0.3}
k:
  policy_kwargs: {components: K}
c:
  policy_kwargs: {components: C}
c2:
  policy_kwargs: {components: C2}
c9:
  policy_kwargs: {components: C9}
d:
  policy_kwargs: {components: D}

# Figure 7, section 5.3: each value as a homogeneous single Gaussian, and all three as the diverse mixture.
# The standard value of each row (std1.0, arch200, elu, lr2e-4) is the MPO variant; the homogeneous mixture is rhpo.
std0.3:
  policy_kwargs: {components: [{type: gaussian, init_std: 0.3}]}
std1.0:
  policy_kwargs: {components: [{type: gaussian, init_std: 1.0}]}
std3.0:
  policy_kwargs: {components: [{type: gaussian, init_std: 3.0}]}
std_mix:
  policy_kwargs:
    components: [{type: gaussian, init_std: 0.3}, {type: gaussian, init_std: 1.0}, {type: gaussian, init_std: 3.0}]

arch20:
  policy_kwargs: {components: [{type: gaussian, net_arch: [20]}]}
arch200:
  policy_kwargs: {components: [{type: gaussian, net_arch: [200]}]}
arch200x200:
  policy_kwargs: {components: [{type: gaussian, net_arch: [200, 200]}]}
arch_mix:
  policy_kwargs:
    components: [{type: gaussian, net_arch: [20]}, {type: gaussian, net_arch: [200]}, {type: gaussian, net_arch: [200, 200]}]

elu:
  policy_kwargs: {components: [{type: gaussian, activation: elu}]}
leaky_relu:
  policy_kwargs: {components: [{type: gaussian, activation: leaky_relu}]}
tanh:
  policy_kwargs: {components: [{type: gaussian, activation: tanh}]}
act_mix:
  policy_kwargs:
    components: [{type: gaussian, activation: elu}, {type: gaussian, activation: leaky_relu}, {type: gaussian, activation: tanh}]

# Policy learning rates 2 x {1e-5, 1e-4, 1e-3}.
lr2e-5:
  policy_kwargs: {components: [{type: gaussian, learning_rate: 2.0e-5}]}
lr2e-4:
  policy_kwargs: {components: [{type: gaussian, learning_rate: 2.0e-4}]}
lr2e-3:
  policy_kwargs: {components: [{type: gaussian, learning_rate: 2.0e-3}]}
lr_mix:
  policy_kwargs:
    components:
      - {type: gaussian, learning_rate: 2.0e-5}
      - {type: gaussian, learning_rate: 2.0e-4}
      - {type: gaussian, learning_rate: 2.0e-3}
