<?xml version="1.0" encoding="utf-8"?>
<!-- Cornell box with a point light: what the local model misses - shadows and colour bleeding.
     The classic box (red left wall, green right wall, white floor, ceiling and back wall,
     open front; a tall and a short rotated box) lit by one point light just below the
     ceiling. `local` lets the light through the boxes (no shadows) and replaces every bounce
     by a constant ambient term; `global` (path tracing) shows the boxes' hard shadows, the red
     and green walls tinting the white surfaces and box sides next to them, and the light
     that the bright spot on the ceiling sends back down (box fronts, floor, corners).

     Parameters: res, spp, ambient (local_phong's I_a), light (point intensity, rgb),
     light_y (height of the light; the ceiling is at y = 1: at 0.9 the hot spot the light
     makes on the ceiling turns the path-traced image noisy), exponent (the boxes' shininess).
     The geometry follows Mitsuba's mi.cornell_box(): walls from -1 to 1, camera at (0, 0, 3.9).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.08"/>
    <default name="light" value="2.0, 1.95, 1.85"/>
    <default name="light_y" value="0.8"/>
    <default name="exponent" value="40"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="39.3077"/>
        <string name="fov_axis" value="smaller"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="100"/>
        <transform name="to_world">
            <lookat origin="0, 0, 3.9" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <!-- Materials: the Cornell box's colours with a faint Phong highlight on the walls and a
         sharper one on the boxes. kd + ks stays at or below 0.8: near 1 the box turns into an
         integrating sphere and the path-traced image is mostly interreflection. -->
    <bsdf type="phong" id="white">
        <rgb name="diffuse_reflectance" value="0.72, 0.69, 0.65"/>
        <rgb name="specular_reflectance" value="0.08"/>
        <float name="exponent" value="10"/>
    </bsdf>
    <bsdf type="phong" id="red">
        <rgb name="diffuse_reflectance" value="0.63, 0.065, 0.05"/>
        <rgb name="specular_reflectance" value="0.08"/>
        <float name="exponent" value="10"/>
    </bsdf>
    <bsdf type="phong" id="green">
        <rgb name="diffuse_reflectance" value="0.14, 0.45, 0.09"/>
        <rgb name="specular_reflectance" value="0.08"/>
        <float name="exponent" value="10"/>
    </bsdf>
    <bsdf type="phong" id="box">
        <rgb name="diffuse_reflectance" value="0.6, 0.58, 0.55"/>
        <rgb name="specular_reflectance" value="0.25"/>
        <float name="exponent" value="$exponent"/>
    </bsdf>

    <!-- The light -->
    <emitter type="point" id="light">
        <point name="position" x="0" y="$light_y" z="0"/>
        <rgb name="intensity" value="$light"/>
    </emitter>

    <!-- Walls: rectangles from -1 to 1, each turned so its front (+z) faces into the box -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <translate y="-1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <rotate x="1" angle="90"/>
            <translate y="1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <translate z="-1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="red_wall">
        <transform name="to_world">
            <rotate y="1" angle="90"/>
            <translate x="-1"/>
        </transform>
        <ref id="red"/>
    </shape>
    <shape type="rectangle" id="green_wall">
        <transform name="to_world">
            <rotate y="1" angle="-90"/>
            <translate x="1"/>
        </transform>
        <ref id="green"/>
    </shape>

    <!-- The boxes: unit cubes (-1..1) scaled, rotated and moved as in mi.cornell_box() -->
    <shape type="cube" id="short_box">
        <transform name="to_world">
            <scale value="0.3"/>
            <rotate y="1" angle="-17"/>
            <translate x="0.335" y="-0.7" z="0.38"/>
        </transform>
        <ref id="box"/>
    </shape>
    <shape type="cube" id="tall_box">
        <transform name="to_world">
            <scale x="0.3" y="0.61" z="0.3"/>
            <rotate y="1" angle="18.25"/>
            <translate x="-0.33" y="-0.4" z="-0.28"/>
        </transform>
        <ref id="box"/>
    </shape>
</scene>
