<?xml version="1.0" encoding="utf-8"?>
<!-- Spotlight: a point source restricted to a cone - a soft-edged pool of light and hard shadows.
     One of the slides' simple light sources. A spot light above and in front of a sphere, a
     box and a cylinder throws a pool of light on the floor: full intensity inside beam_width,
     falling off smoothly to zero at cutoff_angle. `local` shows the pool and the objects' shading
     but no shadows, and outside the cone only the ambient term; `global` shows the objects'
     hard shadows inside the pool, and light bounced off the pool into the dark around it and
     onto the back wall.

     Parameters: res, spp, ambient (local_phong's I_a), intensity (the spot's, rgb),
     cutoff (cutoff_angle, degrees), beam (beam_width, degrees), spot_pos (its position),
     spot_target (where it points).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.04"/>
    <default name="intensity" value="90, 85, 75"/>
    <default name="cutoff" value="32"/>
    <default name="beam" value="22"/>
    <default name="spot_pos" value="1.5, 5.5, 2.5"/>
    <default name="spot_target" value="-0.1, 0, -0.2"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0, 3.2, 7.5" target="0, 0.4, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <emitter type="spot" id="spot">
        <rgb name="intensity" value="$intensity"/>
        <float name="cutoff_angle" value="$cutoff"/>
        <float name="beam_width" value="$beam"/>
        <transform name="to_world">
            <lookat origin="$spot_pos" target="$spot_target" up="0, 1, 0"/>
        </transform>
    </emitter>

    <!-- Floor and back wall -->
    <bsdf type="phong" id="floor_material">
        <rgb name="diffuse_reflectance" value="0.65, 0.63, 0.6"/>
        <rgb name="specular_reflectance" value="0.05"/>
        <float name="exponent" value="5"/>
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="10"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <ref id="floor_material"/>
    </shape>
    <shape type="rectangle" id="backdrop">
        <transform name="to_world">
            <scale value="10"/>
            <translate y="5" z="-3"/>
        </transform>
        <ref id="floor_material"/>
    </shape>

    <!-- The objects -->
    <shape type="sphere" id="sphere">
        <point name="center" x="-1.2" y="0.7" z="0.2"/>
        <float name="radius" value="0.7"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.7, 0.12, 0.08"/>
            <rgb name="specular_reflectance" value="0.25"/>
            <float name="exponent" value="60"/>
        </bsdf>
    </shape>
    <shape type="cube" id="box">
        <transform name="to_world">
            <scale value="0.5"/>
            <rotate y="1" angle="30"/>
            <translate x="0.6" y="0.5" z="-0.6"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.25, 0.4, 0.65"/>
            <rgb name="specular_reflectance" value="0.15"/>
            <float name="exponent" value="20"/>
        </bsdf>
    </shape>
    <!-- A capped cylinder: the open tube plus a disk on top (both face outward) -->
    <bsdf type="phong" id="cylinder_material">
        <rgb name="diffuse_reflectance" value="0.75, 0.65, 0.3"/>
        <rgb name="specular_reflectance" value="0.2"/>
        <float name="exponent" value="30"/>
    </bsdf>
    <shape type="cylinder" id="cylinder">
        <point name="p0" x="1.1" y="0" z="1.1"/>
        <point name="p1" x="1.1" y="1.2" z="1.1"/>
        <float name="radius" value="0.35"/>
        <ref id="cylinder_material"/>
    </shape>
    <shape type="disk" id="cylinder_cap">
        <transform name="to_world">
            <scale value="0.35"/>
            <rotate x="1" angle="-90"/>
            <translate x="1.1" y="1.2" z="1.1"/>
        </transform>
        <ref id="cylinder_material"/>
    </shape>
</scene>
