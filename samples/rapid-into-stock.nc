(rapid-into-stock.nc: the second approach is a G0 straight down into the block)
G21 G17 G90 G94 G40 G49 G80
T1 M6
S10000 M3
G0 Z10
G0 X-10 Y0
G1 Z-2 F300
G1 X10 F800
G0 Z10
G0 X-10 Y10
G0 Z-2
G1 X10 F800
G0 Z10
M5
M2
