"""Warp kernels of warpdem, grouped by stage; no host logic lives here.

Imported as ``warpdem.kernels`` (``warpdem/kernels`` is a symlink to this folder, see docs/design.md).

* :mod:`.features` — the frozen feature set a scene is specialised on.
* :mod:`.laws` — ``@wp.func`` physics laws (one per equation), shared by the kernels.
* :mod:`.bodies` — forces reset, integration (leap-frog, Euler's equations for clumps),
  local damping, pebble positions, timestep estimate, blow-up checks.
* :mod:`.grid` — hash-grid candidate pairs with a Verlet skin, shear history carried across rebuilds.
* :mod:`.contact_law` — the contact law (linear, Coulomb slip), shared by pair, wall and bond contacts.
* :mod:`.contacts` — the pair and wall contact kernels that apply it, and their stiffness sums.

Kernels that depend on the scene are built by factories (``make_*_kernels(features)``) that close over
the feature flags with ``wp.static``: a scene without clumps compiles no clump code. Each feature set
gets its own Warp module name, so it compiles once and is cached on disk.
"""
