(A deep approach beside the part, on the side away from the clamp: the tool is well inside the)
(workspace and clear of the stock, but leg y's lower bar, which rises from the platform toward)
(its carriage beyond the +y face, passes through the clamp near that face.)
(Run: orthoglide-post samples/body/leg-into-fixture.nc --machine samples/machine-fixture.toml)
G21 G90 G17
T1 M6
G0 Z30
G0 X0 Y-93
G0 Z-83.2
G0 Z30
M2
