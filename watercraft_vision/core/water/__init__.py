"""The free water: a sky/shore/water scene model fitted to each frame (water.md).

Public API: ``WaterModel(params).segment(image, psi=..., horizon=...) -> WaterResult`` with
``WaterParams.faithful()`` / ``WaterParams.improved()``.
"""

from watercraft_vision.core.water.blobs import WaterBlob
from watercraft_vision.core.water.model import WaterModel
from watercraft_vision.core.water.model import WaterResult
from watercraft_vision.core.water.params import WaterParams

__all__ = ['WaterBlob', 'WaterModel', 'WaterParams', 'WaterResult']
