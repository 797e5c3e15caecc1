# A normalised directory (output of `uwpose normalise`), read by PoseDataModule.
_target_: uwpose.data.PoseDataModule
name: tank1
root: ${paths.normalised_dir}/${data.name}
crop: 224            # centre crop of the stored S x S images (paper: 256 -> 224)
batch_size: 32
num_workers: 0       # > 0 starts worker processes (worth it only for large crops)
pin_memory: false    # true on GPU
seed: ${seed}        # shuffling order depends only on (seed, epoch)
epoch: frames        # frames: an epoch visits every recorded frame once, through one of
                     # its views (a stereo-augmented dataset trains as many steps as its
                     # source: the right camera adds views, not steps); images: every
                     # training image once (the augmented dataset then trains 2x the steps)
progressive: null    # {scale: <0-1>, epochs: <n>}: training images scaled down to scale x
                     # the crop at the first epoch, growing linearly to full size at epoch
                     # n (cheaper early epochs; uwpose.data.progressive). null: full size
