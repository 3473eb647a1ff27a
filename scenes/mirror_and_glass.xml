<?xml version="1.0" encoding="utf-8"?>
<!-- Mirror and glass: what ray tracing adds to the local model, and what it still misses.
     The seed's "ray tracing is a special case for perfectly reflecting surfaces", in the
     Cornell box with its ceiling light: a mirror sphere (a perfect conductor) on the left and
     a glass sphere (a dielectric, index 1.5) on the right. The local model has nothing to say
     about either: a delta lobe reflects light only in one exact direction, which no light
     direction ever meets, and neither has a diffuse reflectance for the ambient term to
     scale, so `local` paints both spheres black. The
     ladder's Whitted rung (mirror and refracted rays, then direct light) shows the room in the
     mirror and through the glass; `global` adds what Whitted ray tracing cannot: the caustic
     the glass focuses onto the floor, light bounced off the walls, and the light seen in the
     mirror lighting the room. The light-path channels split the missing light by the lobe it
     leaves the first surface by: glossy (the mirror) and transmission (the glass).

     Parameters: res, spp, ambient (local_phong's I_a), radiance (the light's, rgb),
     ior (the glass sphere's index of refraction).
     The geometry follows Mitsuba's mi.cornell_box(): walls from -1 to 1, camera at (0, 0, 3.9).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.08"/>
    <default name="radiance" value="18.4, 15.6, 8.0"/>
    <default name="ior" value="1.5"/>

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

    <!-- Materials: the Cornell box's colours with a faint Phong highlight on the walls -->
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

    <!-- The spheres, resting on the floor -->
    <shape type="sphere" id="mirror_sphere">
        <point name="center" x="-0.42" y="-0.62" z="-0.25"/>
        <float name="radius" value="0.38"/>
        <bsdf type="conductor"/>
    </shape>
    <shape type="sphere" id="glass_sphere">
        <point name="center" x="0.42" y="-0.64" z="0.35"/>
        <float name="radius" value="0.36"/>
        <bsdf type="dielectric">
            <float name="int_ior" value="$ior"/>
        </bsdf>
    </shape>
</scene>
