(indexed-ac.nc: 3+2 indexed slotting on the 5-axis Orthoglide, samples/machine-5axis.toml)
(five 6 x 2 mm through slots: the top face at A0 C0, the four side faces at A90, C0/90/180/270)
(x, y, z are the tool point in the part frame: tool centre point control, LinuxCNC xyzac-trt)
G21 G17 G90 G94 G40 G49 G80
T1 M6
S10000 M3
F600
G0 X-30 Y0 Z10 A0 C0 (top face: tool axis along the part's +Z)
G1 X-30 Y0 Z-2 A0 C0 (down to depth beside the block)
G1 X30 Y0 Z-2 A0 C0 (through slot along X)
G0 X30 Y0 Z10 A0 C0
G0 X-30 Y35 Z10 A0 C0 (beyond the +Y face)
G0 X-30 Y35 Z10 A90 C0 (index A90: the tool axis turns to the part's +Y)
G0 X-30 Y35 Z-15 A90 C0
G1 X-30 Y18 Z-15 A90 C0 (along the axis to 2 mm below the +Y face, beside the block)
G1 X30 Y18 Z-15 A90 C0 (through slot along X in the +Y face)
G0 X30 Y35 Z-15 A90 C0 (back out along the axis)
G0 X30 Y35 Z-15 A90 C90 (index C90: the tool axis turns to the part's +X)
G0 X35 Y30 Z-15 A90 C90
G1 X18 Y30 Z-15 A90 C90
G1 X18 Y-30 Z-15 A90 C90 (through slot along Y in the +X face)
G0 X35 Y-30 Z-15 A90 C90
G0 X35 Y-30 Z-15 A90 C180 (index C180: the part's -Y)
G0 X30 Y-35 Z-15 A90 C180
G1 X30 Y-18 Z-15 A90 C180
G1 X-30 Y-18 Z-15 A90 C180 (through slot along X in the -Y face)
G0 X-30 Y-35 Z-15 A90 C180
G0 X-30 Y-35 Z-15 A90 C270 (index C270: the part's -X)
G0 X-35 Y-30 Z-15 A90 C270
G1 X-18 Y-30 Z-15 A90 C270
G1 X-18 Y30 Z-15 A90 C270 (through slot along Y in the -X face)
G0 X-35 Y30 Z-15 A90 C270
G0 X-35 Y30 Z-15 A0 C270 (A back to 0, the tool point held beside the block)
G0 X-35 Y30 Z10 A0 C270
G0 X-35 Y30 Z10 A0 C0
M5
M30
