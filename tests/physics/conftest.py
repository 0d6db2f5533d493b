"""The CPU is shared: keep torch to one thread in the physics tests."""
import torch

torch.set_num_threads(1)
