# The shipped reference model (irpred/checkpoints/reference): small enough for <= 20 MB and <= 15 ms per
# scene (32 agents x 6 modes x 50 steps) on 2 CPU cores; trained on the built-in highway-env benchmark.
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
train:
  epochs: 8
  batch_size: 32
  lr: 2.0e-4
  weight_decay: 3.0e-4
  grad_clip_norm: 5.0
  seed: 42
  select_metric: ade_5s
data:
  source: cache
  path: data_cache/highway_intersection
