# `uwpose export --format onnx --quantize int8`: what is quantised, and how
# (onnxruntime.quantization). Override a key with --set KEY=VALUE.
#
# Static QDQ quantisation with activation ranges calibrated on the training split:
# every op of these module scopes (torch name scopes of the exported graph) - the
# convolutions with their ReLU, residual Add and pooling, so no fp32 ReLU sits between
# QuantizeLinear / DequantizeLinear pairs, and the head's first FC (2048 x 2048 for
# PoseLSTM, the affine head's FC for PoseNet). The in-graph resize, the image and
# position (de)normalisation and the final FC 3 / FC 4 stay fp32.
scopes: [network.backbone, network.head.fc]
# LSTM head: dynamic (int8 weights, per-step activation scales: com.microsoft
# DynamicQuantizeLSTM) or fp32.
lstm: dynamic
per_channel: true          # one weight scale per output channel
activation_type: QUInt8    # u8 activations x s8 weights: the AVX-512 VNNI / AVX-VNNI kernels
# 7-bit weights: without VNNI (AVX2 or AVX-512 only) ONNX Runtime's u8 x s8 kernels add
# pairs of products in 16 bits, which saturate with 8-bit weights; on a 2-core AMD EPYC
# Zen 3 (AVX2) that cost 1.9 deg of orientation on the parity test's frames (bound 0.5).
# The vehicle's CPU is not the exporting machine's, so the export does not depend on it.
reduce_range: true
weight_type: QInt8
calibration_frames: 64     # training images, evenly spaced (--calibration-frames)
