# Session-36 experiment (README, "A retrain with another seed"): the shipped reference config
# (python/irpred/configs/reference.yaml) with train.seed 43 instead of 42: how much of the retrains' closed-loop
# difference from the shipped model is the draw of the training run.
# The shipped reference model (irpred/checkpoints/reference): small enough for <= 20 MB and <= 15 ms per
# scene (32 agents x 6 modes x 50 steps) on CPU; trained on the built-in multi-environment highway-env
# benchmark (irpred data generate benchmark: intersection-v0, roundabout-v0, merge-v0) on a shared 2-core
# CPU. Differences from the paper's settings (default.yaml), and why:
# - width 64, 6 epochs (3 at lr 1e-3, 3 at 2e-4) and no risk stage (loss.use_risk: false; one risk
#   epoch costs about 3x a stage-1 epoch): the CPU budget (the shipped run trained epochs 1-3, then
#   `--resume --epochs 6` added 4-6 exactly: the schedule does not depend on the total);
# - the kinematic decoder (model.kinematic): controls integrated through a unicycle, so the futures are
#   physically consistent (issue 9); control_gain 0.1 keeps its steps in position space near the offset
#   decoder's (gain 1 trained 2x worse in a 1-epoch comparison, README);
# - the NLL shapes only sigma/rho (loss.nll_detach_mean) at full weight: calibrated covariances without
#   trading position accuracy; `irpred calibrate` then fits the per-type/speed/step sigma table on val;
# - intentions are trained on the heading/acceleration rule over the 5 s future (loss.intention_target:
#   intention_rule): the intersection route labels name turns that lie beyond the 5 s horizon for about
#   half the agents, which no history can show; left/right are rare (3-4 % each), so they are weighted
#   up (the longitudinal head, whose target is accuracy, is not);
# - the top-1 term (loss.top1_weight) also trains the most probable joint mode, so that the top-1
#   prediction is a good one, not only the best of the 6.
model:
  num_modes: 6
  hidden_dim: 64
  num_heads: 4
  ff_dim: 128
  dropout: 0.1
  lstm_layers: 1
  map_point_dims: [64, 64]
  category_dim: 8
  num_agent_layers: 2
  num_map_layers: 1
  map_neighbors: 16      # nearest polylines per agent in the agent-map attention (0 = all)
  intention_dim: 32
  decoder_dim: 128
  kinematic: true
  control_gain: 0.1      # Adam's function-space steps of the control head scaled to the offset decoder's
  av_embedding: true
loss:
  tau: 0.5
  nll_weight: 1.0
  nll_detach_mean: true
  intention_target: intention_rule
  lateral_class_weights: [6.0, 1.0, 6.0]   # rule labels on the train split: left 3 %, straight 93 %, right 4 %
  use_risk: false        # the risk stage costs about 3x an epoch: off for the CPU budget (see the README)
  risk_start_epoch: 6
  risk_max_agents: 4
  top1_weight: 3.0
  top1_start_epoch: 2
  top1_nll_weight: 1.0
train:
  epochs: 6              # the shipped run
  batch_size: 32
  lr: 1.0e-3
  lr_step_epochs: 3      # x lr_gamma after every 3 epochs: 1e-3 for epochs 1-3, 2e-4 for epochs 4-6
  lr_gamma: 0.2
  weight_decay: 3.0e-4
  grad_clip_norm: 5.0
  seed: 43
  num_threads: 1
  select_metric: ade_5s
data:
  source: cache
  path: data_cache/highway/intersection-v0,data_cache/highway/roundabout-v0,data_cache/highway/merge-v0
  max_samples: 0
  max_eval_samples: 600
