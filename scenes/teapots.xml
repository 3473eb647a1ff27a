<?xml version="1.0" encoding="utf-8"?>
<!-- Utah teapots that differ only in their Phong parameters: plastic (shininess 5-10) to metal (100-200).
     The slides' last example: six copies of one mesh (meshes/teapot.ply, placed by to_world
     transforms), each with its own kd, ks and exponent. Front row, left to right: matte red
     plastic (alpha 5), blue plastic (alpha 10), glossy white ceramic (alpha 40); back row:
     copper (alpha 100), gold (alpha 150) and silver (alpha 200), whose colour sits in ks
     rather than kd. One point light from the upper left. In `local` every teapot is lit
     alone and the floor has no shadows; in `global` the teapots shadow the floor, the
     metals mirror the lit floor in their glossy lobes and the floor under each pot darkens.

     Parameters: res, spp, ambient (local_phong's I_a), light (point intensity, rgb),
     light_pos (its position), lobe (phong | blinn, for every teapot).
-->
<scene version="3.0.0">
    <default name="res" value="256"/>
    <default name="spp" value="64"/>
    <default name="ambient" value="0.08"/>
    <default name="light" value="150, 150, 150"/>
    <default name="light_pos" value="-4, 7, 5"/>
    <default name="lobe" value="phong"/>

    <integrator type="local_phong">
        <string name="form" value="physical"/>
        <rgb name="ambient" value="$ambient"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="44"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0, 5.6, 6.4" target="0, 0.4, -0.25" up="0, 1, 0"/>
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

    <!-- Studio: a floor and a back wall, both facing the teapots -->
    <bsdf type="phong" id="studio">
        <rgb name="diffuse_reflectance" value="0.55, 0.55, 0.52"/>
        <rgb name="specular_reflectance" value="0.05"/>
        <float name="exponent" value="5"/>
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="12"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <ref id="studio"/>
    </shape>
    <shape type="rectangle" id="backdrop">
        <transform name="to_world">
            <scale value="12"/>
            <translate y="6" z="-5"/>
        </transform>
        <ref id="studio"/>
    </shape>

    <!-- Front row: plastics and ceramic (colour in kd, white ks) -->
    <shape type="ply" id="red_plastic">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <rotate y="1" angle="-30"/>
            <translate x="-1.95" z="1.0"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.7, 0.08, 0.06"/>
            <rgb name="specular_reflectance" value="0.25"/>
            <float name="exponent" value="5"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="ply" id="blue_plastic">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <rotate y="1" angle="-30"/>
            <translate x="0" z="1.0"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.08, 0.2, 0.6"/>
            <rgb name="specular_reflectance" value="0.35"/>
            <float name="exponent" value="10"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="ply" id="ceramic">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <rotate y="1" angle="-30"/>
            <translate x="1.95" z="1.0"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.6, 0.58, 0.55"/>
            <rgb name="specular_reflectance" value="0.35"/>
            <float name="exponent" value="40"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>

    <!-- Back row: metals (little kd, coloured ks, high exponent) -->
    <shape type="ply" id="copper">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <rotate y="1" angle="-30"/>
            <translate x="-2.15" z="-1.5"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.12, 0.05, 0.03"/>
            <rgb name="specular_reflectance" value="0.8, 0.45, 0.3"/>
            <float name="exponent" value="100"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="ply" id="gold">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <rotate y="1" angle="-30"/>
            <translate x="0" z="-1.5"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.12, 0.08, 0.02"/>
            <rgb name="specular_reflectance" value="0.8, 0.6, 0.25"/>
            <float name="exponent" value="150"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
    <shape type="ply" id="silver">
        <string name="filename" value="meshes/teapot.ply"/>
        <transform name="to_world">
            <rotate y="1" angle="-30"/>
            <translate x="2.15" z="-1.5"/>
        </transform>
        <bsdf type="phong">
            <rgb name="diffuse_reflectance" value="0.08, 0.08, 0.08"/>
            <rgb name="specular_reflectance" value="0.85, 0.85, 0.85"/>
            <float name="exponent" value="200"/>
            <string name="lobe" value="$lobe"/>
        </bsdf>
    </shape>
</scene>
