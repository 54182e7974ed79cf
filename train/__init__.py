"""PyTorch training of the depth and pose networks (DeepMatchVO variants)."""
