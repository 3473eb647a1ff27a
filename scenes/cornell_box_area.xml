<?xml version="1.0" encoding="utf-8"?>
<!-- Cornell box with the classic ceiling area light: soft shadows and colour bleeding.
     The same box as cornell_box, lit by the original small rectangular light just below the
     ceiling, facing down. An area light is not one of the slides' simple light sources:
     `local` (local_phong, area_lights="sample") integrates its light without visibility, so
     the boxes cast no shadows and the ceiling, which the light cannot reach directly, shows
     only the ambient term; `global` shows soft penumbrae under the boxes, a ceiling lit by
     the floor, and red and green light bleeding onto the white surfaces.
     area_lights="point" collapses the light to a point light at its centre (the slides'
     model).

     Parameters: res, spp, ambient (local_phong's I_a), radiance (the light's, rgb),
     area_lights (sample | point), exponent (the boxes' shininess).
     The geometry follows Mitsuba's mi.cornell_box(): walls from -1 to 1, camera at (0, 0, 3.9).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.08"/>
    <default name="radiance" value="18.4, 15.6, 8.0"/>
    <default name="area_lights" value="sample"/>
    <default name="exponent" value="40"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
        <string name="area_lights" value="$area_lights"/>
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

    <!-- The light: a 0.46 x 0.38 rectangle 1 cm below the ceiling, facing down (it emits and
         reflects on that side only), made of the white wall material. -->
    <shape type="rectangle" id="light">
        <transform name="to_world">
            <scale x="0.23" y="0.19"/>
            <rotate x="1" angle="90"/>
            <translate y="0.99" z="0.01"/>
        </transform>
        <ref id="white"/>
        <emitter type="area" id="light_emitter">
            <rgb name="radiance" value="$radiance"/>
        </emitter>
    </shape>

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
