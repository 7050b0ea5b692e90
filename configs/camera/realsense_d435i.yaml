# RealSense D435i colour stream (640x480) on a Clearpath Husky's front mount.
width: 640
height: 480
fx: 615.0
fy: 615.0
cx: 320.0
cy: 240.0
x: 0.35
y: 0.0
z: 0.6
pitch: 0.15
yaw: 0.0
