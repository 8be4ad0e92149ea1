# The shipped reference model (irpred/checkpoints/reference): small enough for <= 20 MB and <= 15 ms per
# scene (32 agents x 6 modes x 50 steps) on CPU; trained on the built-in highway-env benchmark (the whole
# train split, 11,761 samples) on a shared 2-core CPU in about 38 minutes. It keeps the paper's stage
# schedule (the risk loss from epoch 6); the differences from the paper's settings (default.yaml) are for
# the CPU budget: width 64, 8 epochs, lr 1e-3 for the first 5 and 2e-4 (the paper's) from epoch 6; and from
# epoch 6 the top-1 term (loss.top1_weight), which also trains the most probable joint mode so that the
# top-1 prediction is a good one, not only the best of the 6 (weight 6 chosen on the validation split:
# top-1 ADE@5s 0.934 m against 0.947 / 0.970 / 1.034 m with weight 3 / 1 / without the term).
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
loss:
  tau: 0.5
  risk_start_epoch: 6
  use_risk: true
  risk_max_agents: 8
  top1_weight: 6.0
  top1_start_epoch: 6
train:
  epochs: 8
  batch_size: 32
  lr: 1.0e-3
  lr_step_epochs: 5      # x lr_gamma after every 5 epochs: 1e-3 for epochs 1-5, 2e-4 for 6-8
  lr_gamma: 0.2
  weight_decay: 3.0e-4
  grad_clip_norm: 5.0
  seed: 42
  num_threads: 1
  select_metric: ade_5s
data:
  source: cache
  path: data_cache/highway_intersection
  max_samples: 0
  max_eval_samples: 600
