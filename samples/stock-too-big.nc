(stock-too-big.nc: a clean contour, but its 260 mm plate cannot fit the 200 mm cube)
G21 G17 G90 G94 G40 G49 G80
T1 M6
S10000 M3
G0 Z10
G0 X-40 Y-40
G1 Z-1 F300
F900
G1 X40
G1 Y40
G1 X-40
G1 Y-40
G0 Z10
M5
M2
