# Written by `dnmpc compose scenarios/triangle.toml`: regenerate it rather than editing it.
# The run key first: kubectl create secret generic dnmpc-triangle-key --from-literal=run.key=$(openssl rand -hex 32)
apiVersion: v1
kind: ConfigMap
metadata:
  name: dnmpc-triangle-scenario
data:
  scenario.toml: |
    # Example 5.6.1: strongly connected triangle of three AUVs (METHOD.md 13).
    # Equilateral triangle of side 15, oriented at 45 degrees; the leader (1) follows
    # a reference moving at the cruise speed along way-points with right-angle turns.
    name = "triangle"
    seed = 1
    duration = 60.0
    r_min = 5.0                      # R_min
    codec = "nnlm:8"

    [reference]                      # the leader's goal: cruise along the way-points
    waypoints = [[0.0, 0.0], [60.0, 60.0], [120.0, 0.0], [180.0, 60.0]]   # two right-angle turns
    speed = 2.0
    turn_radius = 5.0                # corners rounded at 0.4 rad/s, within the 1 rad/s turn-rate bound (D17)

    [defaults]                       # every agent unless it says otherwise
    model = "auv"                    # [5.94], r = 0.1 (METHOD.md 13)
    T = 0.1
    Np = 20
    Nc = 8
    Q = [0.1, 0.1, 1.0, 0.1, 0.1, 1.0]
    R = [0.01, 0.01]
    S_factor = 0.25                  # S^ij = 0.25 Q
    filter_constant = 0.95

    [[agents]]
    id = 1
    role = "leader"
    slot = [0.0, 0.0]                # formation position relative to the leader (alignment a^ij from slots)
    x0 = [0.0, 0.0, 0.7853981634, 1.414213562, 1.414213562, 0.0]

    [[agents]]
    id = 2
    clock = { offset = 0.73, drift = 2e-4 }    # local = (1 + drift) reference + offset
    slot = [-14.489, -3.882]
    x0 = [-14.489, -3.882, 0.7853981634, 1.414213562, 1.414213562, 0.0]

    [[agents]]
    id = 3
    clock = { offset = -1.21, drift = -1e-4 }
    slot = [-3.882, -14.489]
    x0 = [-3.882, -14.489, 0.7853981634, 1.414213562, 1.414213562, 0.0]

    [graph]
    undirected = [[1, 2], [1, 3], [2, 3]]   # every pair communicates both ways
    directed = []                           # [from, to]: "to" receives from "from"

    [network]
    v_max = 3.0                      # Delta_bar = R_min / v_max [5.23] = 1.67 s
    delay = { dist = "uniform", low = 0.1, high = 0.6 }   # U(T, 6T), independent per direction

    [uncertainty]                    # the thesis runs carry only the compression error
    xi_N = 0.05                      # compression error bound [5.20] (nn:8 measures 3.1e-2 at np = 40)
    xi_x = 0.0
    e_x = 0.0
    e_w = 0.0
    constraint_margin = 1e-4         # the controller's one-RK4-step model against the plant's 0.01 s
                                     # integration: <= 1.1e-4 per step (docs/decisions.md D10, D15)
