# The small CPU setting for the embedded dataset and the tests: ResNet-18, the cache's training size,
# few steps. The paper's setting is the Options defaults (ResNet-50, 200k steps).
num_layers: 18
batch_size: 4
max_steps: 300
log_every: 10
val_every: 100
checkpoint_every: 100
threads: 2
