"""2-D OpenSeesPy frame of the highway pile-slab bridge of Xu et al. 2025: one 15 x 8 m
continuous unit, one precast slab strip (2.9 m of the four-slab deck) with the one pipe pile
of each pile row under it. Builds the model only (nodes, elements, masses, supports); vpbi
runs the analyses (bridge.model = "opensees", lane_nodes = the deck nodes 1 ... 241,
0.5 m apart). Units N, m, kg, s; x along the bridge from the entry end, y up.

The pier height (the pile's free length above ground) is PIER_HEIGHT, 8.4 m unless the
code that runs this file sets it first: pile_slab_h5p4.py and pile_slab_h11p4.py beside
it run this file with 5.4 m and 11.4 m (vpbi caches a script's results by its own
content, so each height is a script of its own).

- Deck: the slab strip, continuous over the 15 spans (C40, a 0.5 m depth assumed, as
  cases/seed003_pile_slab_row.toml), 16 elements per span, consistent mass.
- Transition piers (x = 0 and 120 m, the unit's ends): the slab on a sliding rubber
  bearing, taken as Xu et al. 2025 model it: a vertical support (x and rotation free).
- Continuous piers (x = 8 ... 112 m): pier-girder consolidation, the pile top rigidly
  joined to the deck (a stiff, massless 0.25 m arm from the slab soffit up to the deck
  axis). Above ground the pile is free (PIER_HEIGHT); below ground it is on lateral
  Winkler springs (m method, k = m z b0 per metre of pile) to a fixed toe BURIED m deeper.
The values the paper does not give are assumptions, listed in README.md beside this file.
"""

import math

import openseespy.opensees as ops

PIER_HEIGHT = float(globals().get("PIER_HEIGHT", 8.4))  # m, ground to the slab soffit

SPAN, N_SPANS, EL_PER_SPAN = 8.0, 15, 16
E_DECK = 3.25e10  # Pa, C40
B_SLAB, H_SLAB = 2.9, 0.5  # m: one precast slab; depth assumed
A_DECK, I_DECK = B_SLAB * H_SLAB, B_SLAB * H_SLAB**3 / 12.0  # 1.45 m^2, 0.0302 m^4
M_DECK = 2500.0 * A_DECK + 2400.0 * B_SLAB * 0.1  # kg/m: slab and 0.1 m of asphalt, 4321

E_PILE = 3.80e10  # Pa, C80
D_PILE, WALL = 0.5, 0.1  # m: PHC 500 pipe pile
D_IN = D_PILE - 2 * WALL
A_PILE = math.pi / 4 * (D_PILE**2 - D_IN**2)  # 0.126 m^2
I_PILE = math.pi / 64 * (D_PILE**4 - D_IN**4)  # 2.67e-3 m^4
M_PILE = 2500.0 * A_PILE  # kg/m (no soil or water carried with it)
ARM = 0.5 * H_SLAB  # m: the pile top (slab soffit) below the deck axis

BURIED = 20.0  # m of pile in the soil (assumed), to a fixed toe
M_SOIL = 10.0e6  # N/m^4: m-method coefficient of the soil (assumed, a stiff clay / silt)
B0 = 0.9 * (1.5 * D_PILE + 0.5)  # m: the m method's calculation width of a round pile
G_SOIL, NU_SOIL = 20.0e6, 0.4  # Pa, -: the soil's shear modulus and Poisson ratio (assumed)
# shaft (skin friction) springs [N/m per metre of pile]: 2 pi G / zeta, zeta = ln(r_m / r0),
# r_m = 2.5 L (1 - nu) (Randolph and Wroth 1978, a pile in elastic soil): 2.7e7 N/m^2
K_SHAFT = 2 * math.pi * G_SOIL / math.log(
    2.5 * BURIED * (1 - NU_SOIL) / (0.5 * D_PILE))
FREE_EL, BURIED_EL = max(4, round(PIER_HEIGHT / 1.0)), round(BURIED / 1.0)

ops.model("basic", "-ndm", 2, "-ndf", 3)
ops.geomTransf("Linear", 1)

# deck: nodes 1 ... 241, elements 1 ... 240; transition piers: vertical supports at the ends
n_deck = N_SPANS * EL_PER_SPAN + 1
for i in range(n_deck):
    ops.node(1 + i, SPAN * i / EL_PER_SPAN, 0.0)
ops.fix(1, 0, 1, 0)
ops.fix(n_deck, 0, 1, 0)
for i in range(n_deck - 1):
    ops.element("elasticBeamColumn", 1 + i, 1 + i, 2 + i, A_DECK, E_DECK, I_DECK, 1,
                "-mass", M_DECK, "-cMass")

# continuous piers: pile j (1 ... 14) under x = 8 j; nodes 1000 j + k, k = 0 the toe,
# counting up to the slab soffit; the arm joins the soffit to the deck node
y_top, y_ground = -ARM, -ARM - PIER_HEIGHT
for j in range(1, N_SPANS):
    x = SPAN * j
    levels = [y_ground - BURIED * (1 - k / BURIED_EL) for k in range(BURIED_EL)]
    levels += [y_ground + PIER_HEIGHT * k / FREE_EL for k in range(FREE_EL + 1)]
    tags = [1000 * j + k for k in range(len(levels))]
    for tag, y in zip(tags, levels):
        ops.node(tag, x, y)
    ops.fix(tags[0], 1, 1, 1)  # the pile toe
    for k in range(len(tags) - 1):
        ops.element("elasticBeamColumn", 100000 + tags[k], tags[k], tags[k + 1], A_PILE,
                    E_PILE, I_PILE, 1, "-mass", M_PILE, "-cMass")
    deck = 1 + j * EL_PER_SPAN
    ops.element("elasticBeamColumn", 200000 + j, tags[-1], deck, 1000 * A_PILE, E_PILE,
                1000 * I_PILE, 1)  # the rigid arm (massless)
    # soil springs on the buried nodes above the toe, dz the node's share of the pile
    # (half a segment at the ground node): lateral m z b0 dz (at the ground node the
    # integral of m z b0 over its half segment), vertical K_SHAFT dz
    dz = BURIED / BURIED_EL
    for k in range(1, BURIED_EL + 1):
        depth = y_ground - levels[k]
        share = 0.5 * dz if k == BURIED_EL else dz
        k_lateral = M_SOIL * max(depth, 0.25 * dz) * B0 * share
        anchor, mat = 500000 + 1000 * j + k, 2 * (1000 * j + k)
        ops.node(anchor, x, levels[k])
        ops.fix(anchor, 1, 1, 1)
        ops.uniaxialMaterial("Elastic", mat, k_lateral)
        ops.uniaxialMaterial("Elastic", mat + 1, K_SHAFT * share)
        ops.element("zeroLength", 300000 + 1000 * j + k, anchor, tags[k], "-mat", mat,
                    mat + 1, "-dir", 1, 2)
