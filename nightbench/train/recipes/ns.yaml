# nuScenes-Night recipe (paper, Implementation Detail and Supp.): 768x384, batch 4, 20 epochs.
name: ns
width: 768
height: 384
batch_size: 4
epochs: 20
# Adam; learning rate warmed linearly from lr_start to lr over warmup_iters iterations, multiplied by
# lr_decay at each epoch listed in lr_decay_epochs (0-based epoch index at which the decay starts).
lr_start: 3.0e-5
lr: 1.0e-4
warmup_iters: 500
lr_decay_epochs: [15]
lr_decay: 0.5
# networks
encoder_layers: 50
pose_layers: 18
pose_scale: 0.01
min_depth: 0.1
max_depth: 100.0
scales: [0, 1, 2, 3]
pretrained: null          # local torchvision ImageNet state_dict for the depth encoder (never downloaded)
pose_pretrained: null     # local torchvision ResNet-18 state_dict for the pose encoder
flip: true
# losses
smoothness: 1.0e-3        # eta, divided by 2^scale
automask: true
mcie: true
mcie_sigma: 0.004
sbm: true
sbm_epsilon: 20
sbm_beta: 0.98
pbr: true
pbr_coords: true          # concatenate I_p to the discriminator input
g_weight: 4.0e-4          # xi
d_weight: 4.0e-4          # tau
pool_size: 50
# run control
seed: 0
max_steps: null           # stop after this many iterations in total (quick runs); null = all epochs
num_workers: 2
image_cache_mb: 1024      # MiB of prepared frames kept in memory per process (0 = none); loader workers keep theirs for one epoch
log_every: 10
preview_every: 250
checkpoint_every: 500      # iterations between last.pt saves (also saved at each epoch end); 0 = only at the end
amp: true                 # mixed precision, used only on CUDA
