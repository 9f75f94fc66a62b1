<?xml version="1.0" encoding="utf-8"?>
<!-- The smoky box as a Mitsuba 0.6 scene (docs/mitsuba.md): a Cornell box filled with
     homogeneous smoke (the interior of a cube with a null BSDF), lit by a point light in the
     smoke, with a diffuse block and a glass sphere, rendered by the photon mapper (beamrad's
     beam estimate). `beamrad render scenes/smoky-box-mitsuba.xml -D res=128 -o box.exr`;
     its hand-written TOML twin is tests/mitsuba/smoky-box-mitsuba.toml. -->
<scene version="0.6.0">
	<default name="res" value="256"/>
	<default name="spp" value="4"/>

	<integrator type="photonmapper">
		<integer name="maxDepth" value="9"/>
		<integer name="volumePhotons" value="400000"/>
		<integer name="globalPhotons" value="200000"/>
		<integer name="lookupSize" value="32"/>
	</integrator>

	<sensor type="perspective">
		<float name="fov" value="36"/>
		<transform name="toWorld">
			<lookat origin="0, 1, -3.9" target="0, 1, 0" up="0, 1, 0"/>
		</transform>
		<sampler type="independent">
			<integer name="sampleCount" value="$spp"/>
		</sampler>
		<film type="hdrfilm">
			<integer name="width" value="$res"/>
			<integer name="height" value="$res"/>
			<rfilter type="box"/>
		</film>
	</sensor>

	<medium type="homogeneous" id="smoke">
		<rgb name="sigmaA" value="0.03, 0.03, 0.03"/>
		<rgb name="sigmaS" value="0.3, 0.3, 0.3"/>
		<phase type="hg">
			<float name="g" value="0.3"/>
		</phase>
	</medium>

	<bsdf type="twosided" id="white">
		<bsdf type="diffuse">
			<rgb name="reflectance" value="0.73, 0.73, 0.73"/>
		</bsdf>
	</bsdf>
	<bsdf type="twosided" id="red">
		<bsdf type="diffuse">
			<rgb name="reflectance" value="0.63, 0.065, 0.05"/>
		</bsdf>
	</bsdf>
	<bsdf type="twosided" id="green">
		<bsdf type="diffuse">
			<rgb name="reflectance" value="0.14, 0.45, 0.091"/>
		</bsdf>
	</bsdf>

	<!-- Rectangles are [-1, 1]^2 at z = 0, facing +z: each wall turned to face the room. -->
	<shape type="rectangle"> <!-- floor -->
		<transform name="toWorld"><rotate x="1" angle="-90"/></transform>
		<ref id="white"/>
	</shape>
	<shape type="rectangle"> <!-- ceiling -->
		<transform name="toWorld"><rotate x="1" angle="90"/><translate y="2"/></transform>
		<ref id="white"/>
	</shape>
	<shape type="rectangle"> <!-- back wall -->
		<transform name="toWorld"><rotate y="1" angle="180"/><translate y="1" z="1"/></transform>
		<ref id="white"/>
	</shape>
	<shape type="rectangle"> <!-- the x = -1 wall (on the right in the image) -->
		<transform name="toWorld"><rotate y="1" angle="90"/><translate x="-1" y="1"/></transform>
		<ref id="green"/>
	</shape>
	<shape type="rectangle"> <!-- the x = 1 wall -->
		<transform name="toWorld"><rotate y="1" angle="-90"/><translate x="1" y="1"/></transform>
		<ref id="red"/>
	</shape>

	<!-- The smoke fills the room: a cube's interior, with no surface of its own. -->
	<shape type="cube">
		<transform name="toWorld"><translate y="1"/></transform>
		<bsdf type="null"/>
		<ref name="interior" id="smoke"/>
	</shape>

	<shape type="cube"> <!-- the block -->
		<transform name="toWorld">
			<scale x="0.25" y="0.5" z="0.25"/>
			<translate x="-0.5" y="0.5" z="0.25"/>
		</transform>
		<ref id="white"/>
	</shape>
	<shape type="sphere"> <!-- the glass sphere -->
		<point name="center" x="0.45" y="0.375" z="-0.25"/>
		<float name="radius" value="0.375"/>
		<bsdf type="dielectric">
			<float name="intIOR" value="1.5"/>
			<float name="extIOR" value="1"/>
		</bsdf>
	</shape>

	<emitter type="point">
		<point name="position" x="0" y="1.75" z="0"/>
		<rgb name="intensity" value="3, 2.5, 2"/>
		<ref id="smoke"/>
	</emitter>
</scene>
