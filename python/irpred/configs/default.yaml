# IR-Pred with DIPP-like sizes (width 256, 8 heads, FFN 1024, 2-layer LSTM, 2 agent-agent layers) and the
# paper's optimisation (Adam 2e-4, weight decay 3e-4, batch 32). Every key is validated
# (irpred.model.config); omitted keys take the dataclass defaults.
model:
  future_steps: 50
  dt: 0.1
  num_modes: 6
  hidden_dim: 256
  num_heads: 8
  ff_dim: 1024
  dropout: 0.1
  lstm_layers: 2
  history_encoder_groups:
    - [car, van, truck, bus, unknown]
    - [motorcycle, cyclist]
    - [pedestrian]
  map_point_dims: [128, 256]
  category_dim: 16
  relative_distance_scale: 50.0
  num_agent_layers: 2
  num_map_layers: 1
  map_neighbors: 16      # nearest polylines per agent in the agent-map attention (0 = all)
  intention_dim: 64
  decoder_dim: 256
  velocity_prior: true
  position_scale: 10.0   # [m] input positions / sizes are divided by it, position outputs multiplied
  velocity_scale: 10.0   # [m/s] input velocities are divided by it
  min_sigma: 0.05
  max_rho: 0.95
  use_interaction: true
  use_intention: true
  use_relative_encoding: true
loss:
  reg_weight: 0.5
  final_weight: 1.0
  yaw_weight: 0.5
  nll_weight: 0.1
  score_weight: 1.0
  smooth_l1_beta: 1.0
  tau: 0.5
  risk_start_epoch: 6     # stage 1 = epochs 1-5, stage 2 (risk loss) from epoch 6
  use_risk: true
  risk_max_agents: 8      # risk term against the 8 agents nearest to the AV (0 = all)
train:
  epochs: 20
  batch_size: 32
  lr: 2.0e-4
  weight_decay: 3.0e-4
  lr_step_epochs: 0       # 0 = constant learning rate
  lr_gamma: 0.5
  grad_clip_norm: 5.0
  seed: 42
  num_workers: 0
  deterministic: true
  select_metric: ade_5s
data:
  source: cache
  path: data_cache/highway/intersection-v0,data_cache/highway/roundabout-v0,data_cache/highway/merge-v0
  train_split: train
  val_split: val
  test_split: test
