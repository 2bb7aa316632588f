"""The RNW baseline's networks and losses (torch): ResNet encoders, depth/pose nets, PatchGAN, MCIE, SBM."""
