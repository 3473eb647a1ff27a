<?xml version="1.0" encoding="utf-8"?>
<!-- Scattering: light strikes A, some of it scatters to B, back to A, and so on - interreflection dominates.
     The slides' "Scattering" picture. Two tall facing walls with high albedo - A on the
     left (warm orange, kd 0.92/0.62/0.32), B on the right (white, kd 0.9) - a white sphere
     between them, a light floor and a grey back wall. A spot light next to B points at A,
     so A is the only surface the light reaches directly: `direct` is a bright patch on A
     and darkness everywhere else, `local` adds only its flat ambient term, and `global`
     (path tracing) shows B, the sphere and the floor glowing orange with the light that
     came off A - several times brighter than `direct`.

     Parameters: res, spp, ambient (local_phong's I_a), intensity (the spot's, rgb),
     albedo_a, albedo_b (the walls' kd; keep kd + 0.05 <= 1), cutoff (the spot's, degrees).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.15"/>
    <default name="intensity" value="20, 20, 20"/>
    <default name="cutoff" value="25"/>
    <default name="albedo_a" value="0.92, 0.62, 0.32"/>
    <default name="albedo_b" value="0.9, 0.9, 0.9"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0, 1.5, 5.4" target="0, 1.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <!-- The spot, close to wall B, pointing straight at wall A; its cone (25 degrees) misses
         the sphere, the floor and the ceiling -->
    <emitter type="spot" id="spot">
        <rgb name="intensity" value="$intensity"/>
        <float name="cutoff_angle" value="$cutoff"/>
        <float name="beam_width" value="20"/>
        <transform name="to_world">
            <lookat origin="1.2, 1.78, -0.1" target="-1.4, 1.78, -0.1" up="0, 1, 0"/>
        </transform>
    </emitter>

    <!-- Wall A (x = -1.4, facing +x) and wall B (x = +1.4, facing -x): 4 deep, 3 high -->
    <shape type="rectangle" id="wall_a">
        <transform name="to_world">
            <scale x="2" y="1.5"/>
            <rotate y="1" angle="90"/>
            <translate x="-1.4" y="1.5"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="$albedo_a"/>
            <rgb name="specular_reflectance" value="0.05"/>
            <float name="exponent" value="8"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="wall_b">
        <transform name="to_world">
            <scale x="2" y="1.5"/>
            <rotate y="1" angle="-90"/>
            <translate x="1.4" y="1.5"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="$albedo_b"/>
            <rgb name="specular_reflectance" value="0.05"/>
            <float name="exponent" value="8"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale x="1.4" y="2"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.85, 0.85, 0.82"/>
            <rgb name="specular_reflectance" value="0.0"/>
            <float name="exponent" value="1"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <scale x="1.4" y="2"/>
            <rotate x="1" angle="90"/>
            <translate y="3"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.85, 0.85, 0.82"/>
            <rgb name="specular_reflectance" value="0.0"/>
            <float name="exponent" value="1"/>
        </bsdf>
    </shape>
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <scale x="1.4" y="1.5"/>
            <translate y="1.5" z="-2"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.75, 0.75, 0.75"/>
            <rgb name="specular_reflectance" value="0.0"/>
            <float name="exponent" value="1"/>
        </bsdf>
    </shape>

    <!-- The object between A and B -->
    <shape type="sphere" id="sphere">
        <point name="center" x="0" y="0.6" z="0.7"/>
        <float name="radius" value="0.6"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.8, 0.8, 0.8"/>
            <rgb name="specular_reflectance" value="0.1"/>
            <float name="exponent" value="30"/>
        </bsdf>
    </shape>
</scene>
