"""Label vocabulary shared by the writers (imrl_ctrl) and readers (policies) of the data files.

Plain constants, no heavy imports: ``imrl-food-images`` imports this without loading torch.
"""

from __future__ import annotations

#: the physical properties, in the order of the integer labels (the paper's four)
PROPERTIES: tuple[str, ...] = ("granular", "liquid", "semi_solid", "mixture")
#: ``attrs["format"]`` of a food-image file (layout in ``imrl_ctrl/sim/food_images.py``)
FOOD_IMAGES_FORMAT = "imrl-food-images/1"
