# Seconds-long runs on synthetic scenes (tests, CI smoke). Not a model to use.
model:
  num_modes: 3
  hidden_dim: 16
  num_heads: 2
  ff_dim: 32
  dropout: 0.0
  lstm_layers: 1
  map_point_dims: [16]
  category_dim: 4
  num_agent_layers: 1
  intention_dim: 8
  decoder_dim: 16
  kinematic: true
loss:
  risk_start_epoch: 6
  use_risk: false
train:
  epochs: 3
  batch_size: 8
  lr: 2.0e-3
  num_threads: 1
data:
  source: synthetic
  num_train: 32
  num_val: 8
  num_agents: 6
  num_polylines: 4
  polyline_points: 6
