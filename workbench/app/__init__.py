"""The browser viewer (``workbench view``): a thin layer of viser handles over the model.

``state`` holds the pure view-model functions (room edges, the LoS sphere clipped
to the room, colour maps, the heat-map image, ray polylines), ``worker`` the
latest-wins job runner the callbacks post to, ``viewer`` the :class:`Viewer`
that owns the viser server. Nothing is imported here, so ``import
workbench.app`` does no work; use ``from workbench.app.viewer import Viewer``.
"""
