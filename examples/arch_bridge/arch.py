"""2-D OpenSeesPy model of a deck-type (open-spandrel) concrete arch bridge after the
Cetina bridge of Long-span arch bridge study (n.d.): a 216 m deck of ten 21.6 m spans on
two abutments and nine column lines, seven of them standing on a fixed parabolic arch of
140.3 m span and span/rise 6.8. The dimensions the paper does not give are assumptions,
listed in README.md beside this file.

Builds the model only (nodes, elements, masses, supports); vpbi runs the analyses
(bridge.model = "opensees", lane_nodes = the deck nodes 1 ... 481, 0.45 m apart). Units N,
m, kg, s; x along the bridge from the entry abutment, y up.
"""

import openseespy.opensees as ops

RHO = 2500.0  # kg/m^3, reinforced concrete
E_DECK, E_ARCH, E_COL = 36.0e9, 36.0e9, 33.0e9  # Pa: C45/55 (deck, arch), C30/37 (columns)

SPAN, N_SPANS, EL_PER_SPAN = 21.6, 10, 48  # deck spans [m], elements per deck span
A_DECK, I_DECK = 3.81, 0.40  # m^2, m^4: slab 10.5 x 0.25 m on five 1.2 m T-girders
M_DECK = RHO * A_DECK + 2500.0  # kg/m: concrete plus surfacing, kerbs and barriers

ARCH_SPAN, RISE = 140.3, 140.3 / 6.8  # m: springing to springing, rise (span/rise 6.8)
A_ARCH, I_ARCH = 7.56, 7.68  # m^2, m^4: box 9.0 x 2.5 m, walls 0.35 m
CROWN_DEPTH = 3.0  # m from the deck axis down to the arch axis at the crown
A_COL, I_COL = 1.6, 0.085  # m^2, m^4: a pair of 1.0 x 0.8 m columns (0.8 m along x)
GROUND = -15.0  # m: foundation level of the two column lines off the arch
COL_ELEMENTS = 4

X_CROWN = 0.5 * SPAN * N_SPANS  # the arch is centred under the deck
X_SPRING = (X_CROWN - 0.5 * ARCH_SPAN, X_CROWN + 0.5 * ARCH_SPAN)
Y_SPRING = -CROWN_DEPTH - RISE


def arch_y(x):
    """Height of the arch axis [m] at x: a parabola through the springings and crown."""
    u = (x - X_CROWN) / (0.5 * ARCH_SPAN)
    return Y_SPRING + RISE * (1.0 - u * u)


ops.model("basic", "-ndm", 2, "-ndf", 3)
ops.geomTransf("Linear", 1)

# deck: nodes 1 ... 481, elements 1 ... 480; fixed bearing at the entry abutment (x, y),
# a roller at the far one (y)
n_deck = N_SPANS * EL_PER_SPAN + 1
for i in range(n_deck):
    ops.node(1 + i, SPAN * N_SPANS * i / (n_deck - 1), 0.0)
ops.fix(1, 1, 1, 0)
ops.fix(n_deck, 0, 1, 0)
for i in range(n_deck - 1):
    ops.element("elasticBeamColumn", 1 + i, 1 + i, 2 + i, A_DECK, E_DECK, I_DECK, 1,
                "-mass", M_DECK, "-cMass")

# arch: nodes from 1001, fixed at both springings; a node under every column line on it
col_x = [SPAN * k for k in range(1, N_SPANS)]
on_arch = [x for x in col_x if X_SPRING[0] < x < X_SPRING[1]]
breaks = [X_SPRING[0], *on_arch, X_SPRING[1]]
arch_x = [X_SPRING[0]]
for a, b in zip(breaks, breaks[1:]):
    pieces = max(2, round((b - a) / 2.7))
    arch_x += [a + (b - a) * k / pieces for k in range(1, pieces + 1)]
arch_tag = {}
for k, x in enumerate(arch_x):
    tag = 1001 + k
    ops.node(tag, x, arch_y(x))
    arch_tag[round(x, 6)] = tag
ops.fix(1001, 1, 1, 1)
ops.fix(1000 + len(arch_x), 1, 1, 1)
for k in range(len(arch_x) - 1):
    ops.element("elasticBeamColumn", 1001 + k, 1001 + k, 1002 + k, A_ARCH, E_ARCH, I_ARCH,
                1, "-mass", RHO * A_ARCH, "-cMass")

# columns: from the arch (or the ground) up to a top node that carries the deck on a
# bearing (x and y tied to the deck node, rotation free); tags from 2001, 100 per column
for j, x in enumerate(col_x):
    base_y = arch_y(x) if x in on_arch else GROUND
    top_deck = 1 + round(x / SPAN) * EL_PER_SPAN
    first = 2001 + 100 * j
    tags = [arch_tag[round(x, 6)] if x in on_arch else first]
    if x not in on_arch:
        ops.node(first, x, base_y)
        ops.fix(first, 1, 1, 1)
    for k in range(1, COL_ELEMENTS + 1):
        tag = first + k
        ops.node(tag, x, base_y + (0.0 - base_y) * k / COL_ELEMENTS)
        tags.append(tag)
    for k in range(COL_ELEMENTS):
        ops.element("elasticBeamColumn", first + 50 + k, tags[k], tags[k + 1], A_COL, E_COL,
                    I_COL, 1, "-mass", RHO * A_COL, "-cMass")
    ops.equalDOF(top_deck, tags[-1], 1, 2)
