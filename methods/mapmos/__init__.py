"""MapMOS (Mersch et al., RA-L 2023) as a method: ``method`` (the step API), ``network`` (the 4D input and
the one-channel MinkUNet14), ``voxelmap`` (local map and belief), ``settings`` (weights files), ``train``."""
