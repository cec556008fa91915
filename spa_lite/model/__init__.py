"""Model parts: ViT encoder (MAE masking), feature upsampler, feature volume, 3D heads."""
