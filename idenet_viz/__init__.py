"""Pictures of IDE-Net's tags (per pair) and the paper's analysis figures; needs ``idenet[viz]``.

Nothing here is imported by the SDK (``idenet_infer``), which stays numpy + onnxruntime; matplotlib is
imported only when a figure is drawn, so ``import idenet_viz`` works without it and plotting then fails
with the install hint.
"""

from idenet_viz.pair_plots import animate_pair, plot_pair, plot_pair_results
from idenet_viz.style import INSTALL_HINT, type_colour

__all__ = ["INSTALL_HINT", "animate_pair", "plot_pair", "plot_pair_results", "type_colour"]
