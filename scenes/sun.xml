<?xml version="1.0" encoding="utf-8"?>
<!-- Low sun: a distant (directional) light - parallel rays and long parallel shadows.
     The slides' distant source: a light at infinity, so every ray arrives from the same
     direction with the same irradiance (no distance falloff). A sun 15 degrees above the
     horizon lights a column, a sphere, a box and a teapot on a large floor. `local` shows
     every surface that faces the sun lit, the floor evenly bright and no shadows at all;
     `global` shows long shadows, all parallel, stretching to the right, and
     their insides lit only by light bounced off the sunlit floor and objects (there is no
     sky here: the ambient term of `local` stands in for that bounced light).

     Parameters: res, spp, ambient (local_phong's I_a), irradiance (the sun's, rgb),
     sun_dir (the direction the light travels).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.05"/>
    <default name="irradiance" value="5.0, 4.7, 4.1"/>
    <default name="sun_dir" value="0.93, -0.26, -0.26"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="-0.2, 4.8, 7.8" target="-0.4, 0.3, -0.9" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <emitter type="directional" id="sun">
        <vector name="direction" value="$sun_dir"/>
        <rgb name="irradiance" value="$irradiance"/>
    </emitter>

    <!-- A large floor, so it fills the frame up to the top edge -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="40"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.62, 0.58, 0.5"/>
            <rgb name="specular_reflectance" value="0.03"/>
            <float name="exponent" value="5"/>
        </bsdf>
    </shape>

    <!-- The objects, on the left, so their shadows run across the floor -->
    <bsdf type="phong" id="stone">
        <rgb name="diffuse_reflectance" value="0.6, 0.6, 0.62"/>
        <rgb name="specular_reflectance" value="0.1"/>
        <float name="exponent" value="15"/>
    </bsdf>
    <shape type="cylinder" id="column">
        <point name="p0" x="-2.6" y="0" z="-2.4"/>
        <point name="p1" x="-2.6" y="2.2" z="-2.4"/>
        <float name="radius" value="0.22"/>
        <ref id="stone"/>
    </shape>
    <shape type="disk" id="column_cap">
        <transform name="to_world">
            <scale value="0.22"/>
            <rotate x="1" angle="-90"/>
            <translate x="-2.6" y="2.2" z="-2.4"/>
        </transform>
        <ref id="stone"/>
    </shape>
    <shape type="sphere" id="sphere">
        <point name="center" x="-0.9" y="0.55" z="1.9"/>
        <float name="radius" value="0.55"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.7, 0.15, 0.1"/>
            <rgb name="specular_reflectance" value="0.2"/>
            <float name="exponent" value="50"/>
        </bsdf>
    </shape>
    <shape type="cube" id="box">
        <transform name="to_world">
            <scale x="0.45" y="0.6" z="0.45"/>
            <rotate y="1" angle="25"/>
            <translate x="-1.2" y="0.6" z="-3.8"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.2, 0.35, 0.6"/>
            <rgb name="specular_reflectance" value="0.1"/>
            <float name="exponent" value="20"/>
        </bsdf>
    </shape>
    <shape type="ply" id="teapot">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <scale value="1.1"/>
            <rotate y="1" angle="-20"/>
            <translate x="-1.9" z="-0.6"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.75, 0.65, 0.3"/>
            <rgb name="specular_reflectance" value="0.2"/>
            <float name="exponent" value="40"/>
        </bsdf>
    </shape>
</scene>
