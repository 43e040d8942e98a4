"""The visual observation stream: rendered frames, the ResNet-18 encoder, and per-state feature maps."""
