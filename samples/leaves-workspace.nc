(leaves-workspace.nc: a facing pass that runs 20 mm past the cube's +X face)
(the cube is 200 mm, centred on program zero: X must stay within +-100 mm)
G21 G17 G90 G94 G40 G49 G80
T1 M6
S10000 M3
G0 Z10
G0 X-40 Y-20
G1 Z-0.5 F400
G1 X120 F1200
G1 Y-10
G1 X-40
G0 Z10
M5
M2
