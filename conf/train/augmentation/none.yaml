# @package data.augmentation
# No augmentation: training batches are the stored images (uwpose train augmentation=none).
# Hydra turns an empty or null package into {}, so "off" is said explicitly.
enabled: false
