# nuScenes-Night recipe = RNW's released configs/rnw_ns.yaml (the RNW stage) and mono2_ns_day.yaml (the day stage).
# Every key that changes results cites the released config; docs/baseline.md lists where the paper's text differs.
name: ns
width: 768                # rnw_ns.yaml dataset.width (down_scale: False; the stored images are already halved)
height: 384               # rnw_ns.yaml dataset.height
batch_size: 4             # rnw_ns.yaml imgs_per_gpu: batch per process (per GPU)
published_world_size: 4   # GPUs of the published run (paper: four RTX 2080 Ti; the release's train.sh runs rnw_ns on 2)
epochs: 20                # rnw_ns.yaml total_epochs
# Adam (betas 0.9, 0.999) for depth+pose and for the discriminator, both at lr (models/rnw.py configure_optimizers),
# multiplied by lr_decay at each 0-based epoch in lr_decay_epochs (MultiStepLR milestones [15], gamma 0.5, stepped
# per epoch). The released code has no warm-up; the paper's text describes one (3e-5 -> 1e-4 over 500 iterations):
# --set warmup_iters=500 reproduces that text.
lr_start: 3.0e-5
lr: 1.0e-4                # rnw_ns.yaml learning_rate
warmup_iters: 0
lr_decay_epochs: [15]
lr_decay: 0.5
# networks (rnw_ns.yaml depth_num_layers, pose_num_layers, scales, min_depth, max_depth)
encoder_layers: 50
pose_layers: 18
pose_scale: 0.01
min_depth: 0.1
max_depth: 100.0
scales: [0, 1, 2, 3, 4]   # five disparity scales, losses averaged over them
input_order: bgr          # the released loaders feed cv2.imread's BGR images to the networks
pretrained: imagenet      # depth encoder: imagenet (torch hub), none, or a local torchvision state_dict file
pose_pretrained: imagenet # pose encoder, likewise
flip: true                # RandomHorizontalFlipWithIntrinsic(0.5)
intrinsics: release       # principal point on resize c*s and on flip W - c (transforms/cv2_transforms.py
                          # ResizeWithIntrinsic, RandomHorizontalFlipWithIntrinsic); pixel-centre: exact geometry
# losses
smoothness: 1.0e-3        # rnw_ns.yaml disparity_smoothness (eta), divided by 2^scale, on mean-normalised disparity
automask: true            # rnw_ns.yaml automask
mcie: true                # rnw_ns.yaml use_equ
mcie_sigma: 0.004         # rnw_ns.yaml equ_limit
sbm: true                 # rnw_ns.yaml use_static_mask
sbm_epsilon: 20           # rnw_ns.yaml static_mask_quantile 0.2, in percent
sbm_beta: 0.98            # models/rnw.py EWMA(momentum=0.98), updated per scale and per source frame
pbr: true
pbr_coords: true          # rnw_ns.yaml use_position_map: cat(y, x, disparity / mean) into the discriminator
g_weight: 4.0e-4          # rnw_ns.yaml G_weight (xi)
d_weight: 4.0e-4          # rnw_ns.yaml D_weight (tau)
pool_size: 50             # models/rnw.py ImagePool(50)
day_model_bn: batch       # the frozen day model under Lightning 1.x: .train() reaches it every epoch, so its
                          # BatchNorm uses batch statistics and updates its buffers (models/rnw.py:23-24, 63);
                          # frozen: eval mode throughout (the paper's intent)
# the day stage (nightbench train day) = mono2_ns_day.yaml: these keys replace the ones above for `train day`.
day:
  batch_size: 8           # mono2_ns_day.yaml imgs_per_gpu (its other keys equal rnw_ns.yaml's)
# run control
seed: 0
max_steps: null           # stop after this many iterations in total (quick runs); null = all epochs
num_workers: 4            # rnw_ns.yaml workers_per_gpu
image_cache_mb: 1024      # MiB of prepared frames kept in memory per process (0 = none); loader workers keep theirs for one epoch
log_every: 10
preview_every: 250
checkpoint_every: 500     # iterations between last.pt saves (also saved at each epoch end); 0 = only at the end
epoch_checkpoint_every: 2 # rnw_ns.yaml checkpoint_epoch_interval: epoch_NNN.pt (0-based NNN) after every 2nd epoch
amp: false                # fp32 as the release (Lightning's default precision); true = mixed precision on CUDA
reference_step: false     # true: compute each iteration without the speed changes of docs/baseline.md (same numbers
                          # to float rounding; for speed comparisons)
