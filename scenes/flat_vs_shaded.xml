<?xml version="1.0" encoding="utf-8"?>
<!-- Why we need shading: spheres coloured with glColor look flat (form=flat); Phong shading makes them round.
     The slides' first example. Three Phong spheres (red, green, blue: a matte, a satin and
     a shiny one) on a floor, lit by one point light from the upper left. With the default
     form="physical", `local` shades each sphere by its diffuse and specular terms (a lit
     side, a terminator, a highlight); `global` adds the spheres' shadows on the floor and
     the floor's light on their undersides. Load it with form="flat" to see what glColor
     gives - every pixel is its surface's kd, so each sphere is a flat disc:

         scene = pk.load_scene("flat_vs_shaded", form="flat"); pk.render(scene, "local")

     (form only changes the local_phong integrator: `direct` and `global` stay shaded.)

     Parameters: res, spp, form (physical | classic | flat), ambient (local_phong's I_a),
     light (point intensity, rgb), light_pos (its position).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="form" value="physical"/>
    <default name="ambient" value="0.06"/>
    <default name="light" value="70, 70, 70"/>
    <default name="light_pos" value="-3.5, 4.5, 4"/>

    <integrator type="local_phong">
        <string name="form" value="$form"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="36"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0, 2.4, 9" target="0, 0.8, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
        </film>
    </sensor>

    <emitter type="point" id="light">
        <point name="position" value="$light_pos"/>
        <rgb name="intensity" value="$light"/>
    </emitter>

    <!-- A floor and a back wall (different greys, so form=flat still shows where they meet) -->
    <bsdf type="phong" id="floor_material">
        <rgb name="diffuse_reflectance" value="0.62, 0.6, 0.56"/>
        <rgb name="specular_reflectance" value="0.0"/>
        <float name="exponent" value="1"/>
    </bsdf>
    <bsdf type="phong" id="wall_material">
        <rgb name="diffuse_reflectance" value="0.4, 0.42, 0.45"/>
        <rgb name="specular_reflectance" value="0.0"/>
        <float name="exponent" value="1"/>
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
        <ref id="wall_material"/>
    </shape>

    <!-- The spheres: same size, different colour and gloss -->
    <shape type="sphere" id="red_sphere">
        <point name="center" x="-1.85" y="0.8" z="0"/>
        <float name="radius" value="0.8"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.75, 0.1, 0.08"/>
            <rgb name="specular_reflectance" value="0.1"/>
            <float name="exponent" value="8"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="green_sphere">
        <point name="center" x="0" y="0.8" z="0"/>
        <float name="radius" value="0.8"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.12, 0.6, 0.15"/>
            <rgb name="specular_reflectance" value="0.25"/>
            <float name="exponent" value="30"/>
        </bsdf>
    </shape>
    <shape type="sphere" id="blue_sphere">
        <point name="center" x="1.85" y="0.8" z="0"/>
        <float name="radius" value="0.8"/>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.1, 0.2, 0.65"/>
            <rgb name="specular_reflectance" value="0.3"/>
            <float name="exponent" value="120"/>
        </bsdf>
    </shape>
</scene>
